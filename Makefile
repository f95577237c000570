# The two commands a fresh machine needs: `make demo` and `make test`.
# Both create the virtual environment when it is missing.
# PYTHON overrides the interpreter used to create the venv.

PYTHON ?= $(shell sh scripts/find_python.sh 3.13)
VENV   ?= .venv
PY     := $(VENV)/bin/python
# The Blender 4.5 LTS variant: Python 3.11 and requirements-4.5.txt.
PYTHON45 ?= $(shell sh scripts/find_python.sh 3.11)
VENV45   ?= .venv-45

.PHONY: venv test test-solver test-45 test-ui pictures docs real-blender lint demo extension clean

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@test -n "$(PYTHON)" || { echo "No Python 3.13 found; set PYTHON=..."; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) scripts/checkout_path.py
	@touch $@

test: venv
	$(PY) -m pytest -q -n 2 --dist loadfile tests --ignore=tests/ui

$(VENV45)/.installed: requirements-4.5.txt
	@test -n "$(PYTHON45)" || { echo "No Python 3.11 found; set PYTHON45=..."; exit 1; }
	$(PYTHON45) -m venv $(VENV45)
	$(VENV45)/bin/python -m pip install --quiet --upgrade pip
	$(VENV45)/bin/python -m pip install --quiet -r requirements-4.5.txt
	$(VENV45)/bin/python scripts/checkout_path.py
	@touch $@

test-45: $(VENV45)/.installed
	$(VENV45)/bin/python -m pytest -q -n 2 --dist loadfile tests --ignore=tests/ui

# The fourth tier: a real, windowed Blender (Debian unstable's LTS in a root of its own, on a
# virtual display; scripts/real_blender.sh). Needs root and Debian's archive; says why and fails
# where it cannot run.
real-blender:
	bash scripts/real_blender.sh setup

test-ui: real-blender
	bash scripts/real_blender.sh run python3 -m pytest -q -p no:cacheprovider tests/ui

# The README's pictures of the UI (docs/images), taken in the real Blender.
pictures: real-blender
	bash scripts/real_blender.sh run python3 scripts/ui_pictures.py

# The generated references: docs/settings.md (from Settings) and docs/cli.md (from the option
# table). The tests fail when they are out of date.
docs: venv
	$(PY) scripts/make_docs.py

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test-solver: venv
	$(PY) -m pytest -q tests/solver

demo: venv
	$(PY) scripts/demo.py

extension: venv
	$(PY) scripts/build_extension.py

clean:
	rm -rf $(VENV) $(VENV45) out .pytest_cache
