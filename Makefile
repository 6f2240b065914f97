# The two set-up commands of the README: `make run` and `make test`.
# Both create and use the virtual environment in .venv.
PYTHON ?= python3.11
# The main job: the app (pass ARGS="--world small_house" and the like).
ARGS ?=
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test check bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/mentalist $(ARGS)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -n 2 --dist loadgroup

check: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: $(STAMP)
	$(VENV)/bin/mentalist bench

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache .ruff_cache
