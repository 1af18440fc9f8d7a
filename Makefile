# uwarm: the two commands users need are `make demo` and `make test`; both set up first.
SHELL := /bin/bash
ENV := source scripts/env.sh &&
SCENARIO ?= paper_disturbance
PYTEST_ARGS ?=
# Two workers: the graphs one at a time on one, the pure tests beside them (tests/conftest.py); 0: serial.
TEST_WORKERS ?= 2

.PHONY: setup demo test bench lint lock clean

setup:
	@bash scripts/setup.sh

demo: setup
	@$(ENV) uwarm demo --scenario $(SCENARIO)

test: setup
	@$(ENV) ruff check src tests bench
	@$(ENV) python -m pytest tests -n $(TEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

# Benchmarks (speed, timing, tracking error): each bench/<name>.py, recorded in bench/results/.
bench: setup
	@$(ENV) python bench/run_all.py $(BENCH)

lint: setup
	@$(ENV) ruff check src tests bench

# Refresh requirements/lock.txt from the current venv after changing a pin on purpose.
lock:
	@.venv/bin/python -m pip freeze --exclude-editable | grep -v -E '^(pip|setuptools|wheel)==' \
	  | sed '1i # Full pinned environment (pip freeze of a working setup), used as constraints so every\n# transitive dependency is the version that was tested. Regenerate: make lock' > requirements/lock.txt

clean:
	rm -rf build install log
