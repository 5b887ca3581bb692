# rapt-monitor developer entry points. Every target bootstraps .venv on first use.
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
RAPT := $(VENV)/bin/rapt
STAMP := $(VENV)/.installed
# the versions the documented figures were measured with (pip constraints; `make lock` refreshes)
LOCK := requirements/lock.txt

.PHONY: setup assets demo test bench lint format clean lock

setup: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) (Python 3.11) on PATH"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c $(LOCK) pip
	$(PY) -m pip install -q -c $(LOCK) -e '.[all,ray,llm]'
	$(RAPT) sim install-assets
	touch $(STAMP)

# Upgrade: a fresh .venv with the newest releases pyproject.toml admits, written to $(LOCK),
# then the whole suite on them. Commit the lock only if the suite passes.
lock:
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) (Python 3.11) on PATH"; exit 1; }
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[all,ray,llm]'
	{ sed -n '/^#/p' $(LOCK); $(PY) -m pip freeze --all --exclude-editable \
	  | grep -v -i -E '^(holosoma|holosoma-inference|mjlab)=='; } > $(LOCK).new && mv $(LOCK).new $(LOCK)
	$(RAPT) sim install-assets
	touch $(STAMP)
	$(PY) -m pytest -q

# G1 model and pretrained policies (holosoma wheels, installed without their heavy dependencies)
assets: $(STAMP)
	$(RAPT) sim install-assets

demo: $(STAMP)
	$(RAPT) demo

# test files run in parallel, one file per worker (at most 4: each imports torch and MuJoCo)
test: $(STAMP)
	$(PY) -m pytest -q -n auto --maxprocesses 4 --dist loadfile

bench: $(STAMP)
	$(PY) benchmarks/run.py

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

format: $(STAMP)
	$(VENV)/bin/ruff format src tests benchmarks

clean:
	rm -rf $(VENV) runs .pytest_cache
