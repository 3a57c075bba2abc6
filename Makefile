# The two promised commands: `make study` and `make test`. Both create .venv if missing.
VENV ?= .venv
PY := $(VENV)/bin/python
PROFILE ?= quick

.PHONY: env study test lint bench clean-runs

env:
	@VENV=$(VENV) bash scripts/setup-env.sh

study: env
	SPL_PROGRESS=$${SPL_PROGRESS:-1} $(PY) -m spl reproduce --profile $(PROFILE)

# Test files run on TEST_WORKERS processes (pytest-xdist; a file stays on one, so a module's fixtures
# are made once); TEST_WORKERS=0 runs them in this process.
TEST_WORKERS ?= 2

test: env
	@$(PY) -m pytest $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; fi; exit $$rc

lint: env
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

bench: env
	$(PY) benchmarks/bench_decode.py

clean-runs:
	rm -rf runs
