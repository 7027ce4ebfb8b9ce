# The two quick-start commands (see README): `make demo` and `make test`.
# Both create .venv with the interpreter on PATH and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml web/package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	cd web && npm ci --no-audit --no-fund --silent
	touch $(STAMP)

.PHONY: install demo test test-live bench
install: $(STAMP)

demo: $(STAMP)
	$(BIN)/exoconsole serve --demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest

# The live session in the browser (real-time loop, E-STOP within 1 s): needs a quiet machine.
test-live: $(STAMP)
	$(BIN)/python -m pytest -m realtime tests/test_e2e_live.py

bench: $(STAMP)
	$(BIN)/exoconsole bench --json
