# Two entry points: `make demo` and `make test`. Both create .venv when missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
STAMP_TEST := $(VENV)/.installed-test

.PHONY: demo test fuzz install clean browser tbb

# The installer: uv (from PyPI, into the venv) resolves and downloads in parallel, 20 s
# against pip's 70 s for the test extra (measured in a fresh venv on the project's 2-core
# machine); pip does the same install
# where uv cannot be had.
INSTALL = { $(VENV)/bin/uv pip install --quiet --python $(PY) $(1) || $(PY) -m pip install --quiet $(1); }

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet uv || $(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(PY) pyproject.toml
	$(call INSTALL,-e '.[peers]')
	touch $@

$(STAMP_TEST): $(PY) pyproject.toml
	$(call INSTALL,-e '.[test]')
	touch $@ $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) -m toolbox demo --out out/demo

# tests/test_report_browser.py opens the demo report in Debian's Chromium
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || { echo "tests/test_report_browser.py needs Chromium: run apt-get install chromium as root" >&2; exit 1; }

# ecospy (the ecos peer of tests/test_cosim_exchange.py and `tics bench cosim`) links Debian's
# libtbb12 (Intel oneTBB)
tbb:
	@ldconfig -p | grep -q 'libtbb\.so\.12' || { [ "$$(id -u)" = 0 ] && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libtbb12 >/dev/null; } || { echo "ecospy needs libtbb12: run apt-get install libtbb12 as root" >&2; exit 1; }

# One BLAS thread for the tests: the loop covariances multiply 115x115 matrices, where
# OpenBLAS's threads only fight over the CI machine's two cores (measured 2 vs 16 ms per step).
# Two pytest workers, one test file each at a time (pytest-xdist --dist loadfile): 277 s
# against 428 s in one process on the 2-core machine. Files in collection order (not
# xdist's most-tests-first): tests/conftest.py collects the longest files first.
test: $(STAMP_TEST) browser tbb
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

# The standing fuzz suite with many more cases than `make test` draws (docs/reliability.md);
# FUZZ_EXAMPLES=N sets the cases per family (the CLI family gets a tenth).
FUZZ_EXAMPLES ?= 20000
fuzz: $(STAMP_TEST)
	FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n 2 --dist loadfile tests/test_fuzz_*.py

clean:
	rm -rf build out .pytest_cache
