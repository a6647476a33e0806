# `make test` and `make demo` build their own virtual environment with the pinned dependencies;
# `make install` also compiles the analysis kernels once (`icemap warm-up`).
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-fast demo bench reproduce quality clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found: install Python 3.11 or run make PYTHON=/path/to/python3.11" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	$(VENV)/bin/icemap warm-up
	@touch $(STAMP)

# Every test and the examples in the docstrings; `make test-fast` leaves out the slow ones (the
# demo, Dask clusters, whole reports, the browser), for a check in about a minute.
test: $(STAMP)
	$(PY) -m pytest -q --doctest-modules src/icemap tests

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow" --doctest-modules src/icemap tests

demo: $(STAMP)
	$(VENV)/bin/icemap demo icemap-demo

bench: $(STAMP)
	$(PY) benchmarks/algorithms.py

# The paper's Tables I-IV on the simulated mission at the paper's frame size (docs/results.md).
reproduce: $(STAMP)
	$(VENV)/bin/icemap simulate repro/mission --frames 600 --size 1600x900 --seed 0 --overwrite
	cat repro/mission/camera.toml benchmarks/reproduce.toml > repro/config.toml
	$(VENV)/bin/icemap analyze repro/mission/mission.mp4 --nav repro/mission/nav.csv \
		--config repro/config.toml -o repro/run --overwrite
	$(VENV)/bin/icemap evaluate repro/run --truth repro/mission/truth.json
	$(VENV)/bin/icemap report repro/run --truth repro/mission/truth.json

# Detection quality of every method on every simulator preset (docs/quality.md; 7 min on 2
# cores with the renders reused, measured; renders are kept in bench-quality/ and reused).
# One preset, fewer frames:
#   .venv/bin/python benchmarks/quality.py --preset hard --frames 200
quality: $(STAMP)
	$(PY) benchmarks/quality.py

clean:
	rm -rf $(VENV) icemap-demo repro bench-quality
