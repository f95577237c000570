# The two commands a fresh machine needs: `make demo` and `make test`.
# Both create the virtual environment when it is missing.
# PYTHON overrides the interpreter used to create the venv.

PYTHON ?= $(shell sh scripts/find_python.sh 3.13)
VENV   ?= .venv
PY     := $(VENV)/bin/python

.PHONY: venv test test-solver demo clean

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@test -n "$(PYTHON)" || { echo "No Python 3.13 found; set PYTHON=..."; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $@

test: venv
	$(PY) -m pytest -q tests

test-solver: venv
	$(PY) -m pytest -q tests/solver

demo: venv
	$(PY) scripts/demo.py

clean:
	rm -rf $(VENV) out .pytest_cache
