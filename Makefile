# Two entry points for a fresh machine: `make start` and `make test` (see README.md).
# Both create a virtual environment in .venv and install robocal with what it pins.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: start test test-fast lint bench bench-identify bench-service bench-latency bench-upload-scale bench-workers clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[camera,service,test]'
	touch $@

start: $(BIN)/.installed
	$(BIN)/robocal serve

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q

# the suite without the tests marked slow (browsers, fuzzed real servers, Monte Carlo)
test-fast: $(BIN)/.installed
	$(BIN)/python -m pytest -q -m "not slow"

# ruff on everything; mypy strict on the library and on the service
lint: $(BIN)/.installed
	$(BIN)/ruff check .
	$(BIN)/mypy robocal
	$(BIN)/mypy backend

# each benchmark prints its machine, its load and its same-run baselines
bench: bench-identify bench-service bench-latency

bench-identify: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_identify.py

bench-service: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_service.py

bench-latency: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_run_latency.py

# not in `bench`: a million poses on SQLite and on a throw-away PostgreSQL (a minute or more, under 1 GB of temporary disk)
bench-upload-scale: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_upload_scale.py

# not part of `bench`: starts a throw-away PostgreSQL (Debian's server binaries) and worker processes
bench-workers: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_workers.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
