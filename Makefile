# Set-up is part of every target: a fresh clone needs only `make demo` or `make test`.
# The constraints file pins the CPU build of torch that this machine carries on disk;
# the package's own dependency ranges (pyproject.toml) stay ordinary.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip

.PHONY: demo test test-slow lint setup clean

$(VENV)/.installed: pyproject.toml constraints-cpu.txt
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints-cpu.txt torch
	$(PIP) install -q -c constraints-cpu.txt -e '.[dev]'
	touch $@

setup: $(VENV)/.installed

demo: $(VENV)/.installed
	$(PY) -m pneutele_gym.cli demo --out runs/demo-episode.png

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the default set, then the heavy one (Ray, process pools, PPO trainings, measurement scripts' kernels);
# docs/performance.md, "Test run", has their times and how to run one folder or the slow set
test: lint
	$(PY) -m pytest -q
	$(PY) -m pytest -q -m heavy

# the long tests (minutes each: a million random steps, long-horizon spectra, the full calibrations)
test-slow: $(VENV)/.installed
	$(PY) -m pytest -q -m slow

clean:
	rm -rf $(VENV)
