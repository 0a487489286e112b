"""The product works from outside the repository: packaged configs, a wheel with the configs, weights and
command lines, and an installed `upen-run` that finishes an episode."""

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
COMMANDS = ("run", "eval", "report", "bench", "scenes", "episodes", "train")


def clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


def test_run_finds_the_packaged_config_from_another_directory(tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    tiny = ["--set", "sensor.width=64", "--set", "sensor.height=64",
            "--set", "mapping.global_shape=[320,320]"]
    cmd = [sys.executable, "-m", "upen_pipeline.cli.run", "--config", "explore", "--method", "fbe",
           "--scenes", "test:0", "--episodes", "1", "--steps", "5", "--out", "out", *tiny]
    done = subprocess.run(cmd, cwd=work, env=clean_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((work / "out" / "summary.json").read_text())
    assert (summary["episodes"], summary["failed"], summary["task"]) == (1, 0, "explore")
    assert "| fbe (RRT, gt) | 1/1 |" in done.stdout
    wrong = subprocess.run([*cmd[:4], "nope", *cmd[5:]], cwd=work, env=clean_env(), capture_output=True,
                           text=True, timeout=300)
    assert wrong.returncode == 2
    assert "config file 'nope' does not exist and is not a packaged config (bench, default" in wrong.stderr


def build_wheel(tmp_path: Path) -> Path:
    """The wheel of a copy of the sources (the build leaves `build/` and egg-info there, not in the repo)."""
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for name in ("upen_pipeline", "slam", "planners"):
        shutil.copytree(REPO / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", ".",
                    "-w", str(dist)], cwd=src, check=True, capture_output=True, timeout=600)
    (wheel,) = dist.glob("upen_pipeline-*.whl")
    return wheel


def venv_with_wheel(tmp_path: Path, wheel: Path) -> Path:
    """A fresh venv holding only the wheel; the dependencies come from this interpreter's site-packages,
    added by a path file (whose own path files, the repo's editable install among them, are not run)."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)],
                   check=True, timeout=300)
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    (Path(purelib) / "upen_test_dependencies.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    install = ["install", "--no-deps", "--no-index", "-q", str(wheel)]
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), *install], check=True,
                   capture_output=True, timeout=600)
    return venv


@pytest.mark.slow
def test_wheel_installs_and_upen_run_finishes_outside_the_repo(tmp_path):
    wheel = build_wheel(tmp_path)
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {n for n in names if n.startswith("upen_pipeline/configs/") and n.endswith(".yaml")}
    assert {f"upen_pipeline/configs/{c}.yaml" for c in ("default", "explore", "pointnav", "noisy", "bench",
                                                        "train")} <= configs
    assert "upen_pipeline/weights/occupancy_ensemble.safetensors" in names
    assert {f"upen_pipeline/cli/{c}.py" for c in ("__init__", *COMMANDS)} <= names
    (entry_file,) = (n for n in names if n.endswith("entry_points.txt"))
    entry_points = zipfile.ZipFile(wheel).read(entry_file).decode()
    assert all(f"upen-{c} = upen_pipeline.cli.{c}:main" in entry_points for c in COMMANDS)

    venv = venv_with_wheel(tmp_path, wheel)
    work = tmp_path / "elsewhere"
    work.mkdir()
    show_file = "import upen_pipeline; print(upen_pipeline.__file__)"
    where = subprocess.run([str(venv / "bin" / "python"), "-c", show_file], cwd=work, env=clean_env(),
                           check=True, capture_output=True, text=True).stdout.strip()
    assert Path(where).is_relative_to(venv), where  # the installed copy, not the repo's
    upen_run = [str(venv / "bin" / "upen-run"), "--task", "explore", "--scenes", "test:0", "--episodes", "1",
                "--steps", "20", "--out", str(work / "run")]
    done = subprocess.run(upen_run, cwd=work, env=clean_env(), capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "| upen (RRT, gt) | 1/1 |" in done.stdout
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert (summary["episodes"], summary["failed"]) == (1, 0)
