# Two commands set up a fresh machine: `make demo` (the main job) and `make test`.
# Both build .venv from the pinned requirements.txt once, and reuse it while requirements.txt
# and setup.py are unchanged (the stamp file is newer than both).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.face_filter-installed
OUT ?= out/demo

.PHONY: venv demo test experiment bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/face-filter demo --out $(OUT)

test: $(STAMP)
	$(BIN)/python -m pytest -q test

experiment: $(STAMP)
	$(BIN)/face-filter experiment --case deterministic --users 1-8 --realizations 20 --out out/deterministic
	$(BIN)/face-filter experiment --case stochastic --users 1-8 --realizations 20 --out out/stochastic

bench: $(STAMP)
	$(BIN)/python bench/run_all.py --json out/bench.json

clean:
	rm -rf build install log out .pytest_cache
