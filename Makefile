# The two commands a fresh machine needs: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean clean-cache browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pfnav demo --out out/demo

# The report's browser test runs Debian's chromium through its chromedriver. Installed here
# when missing (apt-get, as root); when that cannot be done the test says so in one line
# (and fails under any truthy CI: true, 1, yes).
BROWSER_BINS := /usr/bin/chromium /usr/bin/chromedriver
browser:
	@for b in $(BROWSER_BINS); do test -x $$b || missing=1; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian's chromium and chromium-driver for the report's browser test"; \
	  (DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null 2>&1 && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver \
	      >/dev/null 2>&1)) || \
	  echo "could not install chromium and chromium-driver: the browser test will say so"; \
	fi

# pytest on one worker a core (pytest-xdist), each test file on one worker so that its module
# fixtures are built once; each worker keeps its own numba cache (tests/conftest.py)
test: $(STAMP) browser
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(PY) benchmarks/bench_pf.py

clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	rm -rf .numba-cache

clean: clean-cache
	rm -rf $(VENV) out build *.egg-info src/*.egg-info
