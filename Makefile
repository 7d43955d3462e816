# The two commands a fresh machine needs: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test docs results lint bench clean clean-cache browser debian

# cssrlib (the raw GNSS side: RINEX, broadcast ephemerides, navigation messages) declares
# notebook, cartopy, galois and crccheck for its plotting and correction-service parts; the
# modules pfnav uses (rinex, ephemeris, gnss, rawnav) need numpy, scipy and bitstruct only,
# so it is installed without them (pfnav.gnss says so in one line where it is missing)
CSSRLIB := cssrlib==1.2.1

# --no-compile: the dependencies' modules are byte-compiled as they are first imported, not all
# of them at install (plotly, dask, scipy: 44 s against 21 s here)
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --no-compile -e '.[test]'
	$(PY) -m pip install --quiet --no-compile --no-deps $(CSSRLIB)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pfnav demo --out out/demo

# Debian packages the tests use, installed here when missing (apt-get, as root): chromium and
# its chromedriver for the report's browser test, rtklib (convbin, rnx2rtkp) as the raw GNSS
# tests' reference. When that cannot be done the tests say so in one line (and fail under
# any truthy CI: true, 1, yes).
DEBIAN_BINS := /usr/bin/chromium:chromium /usr/bin/chromedriver:chromium-driver \
	/usr/bin/convbin:rtklib /usr/bin/rnx2rtkp:rtklib
browser debian:
	@pkgs=""; for bp in $(DEBIAN_BINS); do b=$${bp%%:*}; p=$${bp#*:}; \
	  test -x $$b || case " $$pkgs " in *" $$p "*) ;; *) pkgs="$$pkgs $$p";; esac; done; \
	if [ -n "$$pkgs" ]; then \
	  echo "installing Debian's$$pkgs for the tests"; \
	  (DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$pkgs >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null 2>&1 && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$pkgs >/dev/null 2>&1)) || \
	  echo "could not install$$pkgs: the tests that need them will say so"; \
	fi

# pytest on one worker a core (pytest-xdist), each test file on one worker so that its module
# fixtures are built once; each worker keeps its own numba cache (tests/conftest.py)
test: $(STAMP) debian
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m sphinx -W -q -b html docs build/docs
	$(PY) -m pytest -q -n auto --dist loadfile

# the documentation (Sphinx; its CLI reference written from the command itself): build/docs
docs: $(STAMP)
	$(PY) -m sphinx -W -q -b html docs build/docs

# the documentation's results page, re-measured from the benchmarks of this commit (about 25
# minutes on 2 cores): docs/results.rst
results: $(STAMP)
	$(PY) benchmarks/results.py

bench: $(STAMP)
	$(PY) benchmarks/bench_pf.py

clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	rm -rf .numba-cache

clean: clean-cache
	rm -rf $(VENV) out build *.egg-info src/*.egg-info
