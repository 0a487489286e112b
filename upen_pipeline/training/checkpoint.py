"""Member checkpoints without pickle: tensors in a safetensors file, everything else as JSON in its header.

One file per member, replaced atomically after each epoch: the model, the best epoch's weights,
the optimizer's per-parameter state, the training record and the run it belongs to. The optimizer's
hyper-parameters are not stored: they come from the config, which the run id pins.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

FORMAT = "upen-member-checkpoint"
VERSION = "1"


@dataclass
class MemberState:
    """What a member needs to continue training exactly where it stopped."""

    run_id: str
    record: dict  # epoch, best_val, best_epoch, bad_epochs, done, stop_reason, history, seconds, ...
    model: dict[str, torch.Tensor]
    optimizer: dict[int, dict[str, torch.Tensor]]  # the optimizer state_dict's "state"
    best: dict[str, torch.Tensor] | None


def _split_optimizer(state: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """Optimizer state -> ('optimizer/<param>/<key>' tensors, JSON-able non-tensor values)."""
    tensors, plain = {}, {}
    for index, values in state.items():
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer/{index}/{key}"] = value
            else:
                plain.setdefault(str(index), {})[key] = value
    return tensors, plain


def save_member_state(path: Path, state: MemberState) -> None:
    """Write `state` to `path` (a .safetensors file) via a temporary file: never half-written."""
    from safetensors.torch import save_file

    optimizer_tensors, optimizer_plain = _split_optimizer(state.optimizer)
    tensors = {f"model/{k}": v for k, v in state.model.items()} | optimizer_tensors
    if state.best is not None:
        tensors |= {f"best/{k}": v for k, v in state.best.items()}
    tensors = {k: v.detach().contiguous().clone() for k, v in tensors.items()}  # no shared storage
    metadata = {
        "format": FORMAT,
        "version": VERSION,
        "run_id": state.run_id,
        "record": json.dumps(state.record),
        "optimizer": json.dumps(optimizer_plain),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=metadata)
    tmp.replace(path)


def _read(path: Path) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            names = f.keys()  # a safetensors file handle is not iterable
            return f.metadata() or {}, {k: f.get_tensor(k) for k in names}
    except (OSError, SafetensorError) as e:
        raise ValueError(
            f"checkpoint '{path}' is damaged or not a safetensors file ({str(e).splitlines()[0]})"
        ) from None


def _prefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_member_state(path: Path) -> MemberState:
    """The state saved by `save_member_state`; a one-line ValueError if the file is not one."""
    meta, tensors = _read(path)
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise ValueError(f"checkpoint '{path}' is not a {FORMAT} v{VERSION} file")
    optimizer: dict[int, dict] = {int(i): dict(v) for i, v in json.loads(meta["optimizer"]).items()}
    for key, value in _prefixed(tensors, "optimizer/").items():
        index, name = key.split("/", 1)
        optimizer.setdefault(int(index), {})[name] = value
    best = _prefixed(tensors, "best/") or None
    return MemberState(
        meta["run_id"], json.loads(meta["record"]), _prefixed(tensors, "model/"), optimizer, best
    )


def optimizer_state(optimizer: torch.optim.Optimizer, state: dict[int, dict]) -> dict:
    """A state_dict for `optimizer`: its own hyper-parameters, the saved per-parameter state."""
    return {"state": state, "param_groups": optimizer.state_dict()["param_groups"]}
