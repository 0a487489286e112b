# One command sets everything up on a fresh machine: every target depends on the venv.
PY      := .venv/bin/python
STAMP   := .venv/.installed
SEED    ?= 0

.PHONY: setup test test-slow explore pointnav eval eval-noisy train bench lint clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@dpkg -s libusb-1.0-0 >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq libusb-1.0-0)
	@test -x $(PY) || python3.11 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,distributed]'
	@touch $(STAMP)

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

explore: setup
	$(PY) -m upen_pipeline.cli.run --task explore --method upen --scenes test --episodes 2 --steps 300 --seed $(SEED) --out runs/explore --viz

pointnav: setup
	$(PY) -m upen_pipeline.cli.run --task pointnav --method upen --scenes test --episodes 2 --seed $(SEED) --out runs/pointnav --viz

eval: setup
	$(PY) -m upen_pipeline.cli.eval --out runs/eval

eval-noisy: setup
	$(PY) -m upen_pipeline.cli.eval --noisy --out runs/eval-noisy

train: setup
	$(PY) -m upen_pipeline.cli.train --config train

bench: setup
	$(PY) -m upen_pipeline.cli.bench --out runs/bench.json

lint: setup
	$(PY) -m ruff check .

clean:
	rm -rf runs .pytest_cache
