# Every target depends on `setup`, so a fresh clone needs only `make demo` or `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
# Paper-scale defaults; override e.g. `make train ARGS="--preset cpu"`.
ARGS   ?=
RUN    ?= latest

export PYTHONUNBUFFERED := 1

.PHONY: setup test test-slow lint bench demo train eval ablate figures reproduce clean learning-check

# --no-compile: pip byte-compiles every installed package (jax, scipy, matplotlib, ...), about
# 40 of a fresh install's 58 s on 2 busy cores; Python compiles what it imports on first use
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q --no-compile -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# pytest-xdist workers: 2 for a 2-core machine; each compiles its own programs and takes up
# to about 5 GB (the tests of the shared tiny run go to one of them, tests/conftest.py)
TEST_JOBS ?= 2

test: setup
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadgroup --durations=20 -m "not slow" tests

test-slow: setup
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadgroup tests

lint: setup
	$(VENV)/bin/ruff check wce_mjx tests experiments assets

bench: setup
	$(PY) -m wce_mjx.lab.bench $(ARGS)

demo: setup
	$(PY) -m wce_mjx.demo $(ARGS)

train: setup
	$(PY) -m wce_mjx.train $(ARGS)

eval: setup
	$(PY) -m wce_mjx.evaluate --run $(RUN) $(ARGS)
	$(PY) -m wce_mjx.figures --run $(RUN)

figures: setup
	$(PY) -m wce_mjx.figures --run $(RUN)

learning-check: setup
	$(PY) experiments/learning_check.py $(ARGS)

ablate: setup
	$(PY) -m wce_mjx.ablate --run $(RUN) $(ARGS)

# The paper's whole experiment (a GPU); run it again to continue. CPU: ARGS="--preset smoke"
reproduce: setup
	$(PY) -m wce_mjx.reproduce $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
