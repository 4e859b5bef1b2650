# Two commands set up a fresh machine: `make demo` (the main job) and `make test`.
# Both build .venv from the pinned requirements.txt once, and reuse it while requirements.txt
# and setup.py are unchanged (the stamp file is newer than both); likewise the ROS interface
# packages of interfaces/ (IFACE_STAMP), built into it once.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.face_filter-installed
# The ROS interface packages that are not on PyPI (tf2_msgs, hri_msgs), built from interfaces/
# into the venv by colcon; rebuilt when their definitions or build wheels change.
IFACE_STAMP := $(VENV)/.face_filter-interfaces
IFACE_SRC := requirements-interfaces.txt $(shell find interfaces -type f -not -path "*/__pycache__/*")
# The pose kernels built ahead of time (core/pose/kernel_aot.py): no numba import nor JIT at a
# node's start; rebuilt when core/pose/kernel*.py change (a stale build is ignored at run time).
AOT_STAMP := face_filter/core/pose/_pose_kernel_aot.sha256
READY := $(STAMP) $(IFACE_STAMP) $(AOT_STAMP)
OUT ?= out/demo

.PHONY: venv demo test test-blas test-fast lint experiment bench reliability detector clean

venv: $(READY)

$(STAMP): requirements.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

# Order-only on the venv: reinstalling the requirements keeps the built packages, so a change of
# requirements.txt or setup.py does not rebuild them.
$(IFACE_STAMP): $(IFACE_SRC) | $(STAMP)
	bash interfaces/build_venv.sh $(VENV)
	touch $(IFACE_STAMP)

$(AOT_STAMP): $(wildcard face_filter/core/pose/kernel*.py) | $(STAMP)
	$(BIN)/python -m face_filter.core.pose.kernel_aot || echo "no ahead-of-time pose kernels: numba's JIT runs them"

demo: $(READY)
	$(BIN)/face-filter demo --out $(OUT)

# The whole suite (CI): lint, the unit layer under other CPUs' BLAS kernels, then every layer.
# test-fast is the unit layer alone, well under a minute.
test: lint $(READY) test-blas
	$(BIN)/python -m pytest -q test

# OpenBLAS picks its kernel by CPU, and each sums in its own order: the unit layer must hold under
# every one (test/numerics.py derives the tolerances), so it runs under three of them here, and
# SkylakeX's where the CPU has AVX-512. The whole suite above runs under this machine's own.
BLAS_KERNELS := Prescott Sandybridge Haswell $(if $(shell grep -qw avx512f /proc/cpuinfo 2>/dev/null && echo y),SkylakeX)

test-blas: $(READY)
	@for kernel in $(BLAS_KERNELS); do \
		echo "unit layer under OPENBLAS_CORETYPE=$$kernel"; \
		OPENBLAS_CORETYPE=$$kernel FACE_FILTER_PROPERTY_EXAMPLES=40 \
			$(BIN)/python -m pytest -q -p no:cacheprovider -m unit test || exit 1; \
	done

# The development loop: the unit layer, with fewer property-test examples than the full suite.
test-fast: $(READY)
	FACE_FILTER_PROPERTY_EXAMPLES=40 $(BIN)/python -m pytest -q -m unit test

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check --quiet .

experiment: $(READY)
	$(BIN)/face-filter experiment --case deterministic --users 1-8 --realizations 20 --out out/deterministic
	$(BIN)/face-filter experiment --case stochastic --users 1-8 --realizations 20 --out out/stochastic

bench: $(READY)
	$(BIN)/python -m bench.run_all --json out/bench.json

# The reliability scenarios at full size (fuzz 10 000, 20 kills, 1 kHz x 60 s load, 1e6-step
# numerics, nodes in network namespaces: needs root and iproute2): out/reliability/*.json, quoted
# in docs/results/RELIABILITY.md.
reliability: $(READY)
	$(BIN)/python -m bench.reliability all --out out/reliability

# The face detector front end (MediaPipe face mesh) in its own environment: mediapipe needs
# numpy<2. `face-filter detect` runs its python as a child process. Optional: demo and test
# never need it; the tests that do are skipped without it.
DETECTOR_VENV ?= .venv-detector
DETECTOR_STAMP := $(DETECTOR_VENV)/.face_filter-installed

detector: $(DETECTOR_STAMP)

$(DETECTOR_STAMP): requirements-detector.txt setup.py
	$(PYTHON) -m venv $(DETECTOR_VENV)
	$(DETECTOR_VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements-detector.txt
	$(DETECTOR_VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(DETECTOR_STAMP)

clean:
	rm -rf build install log out .pytest_cache
