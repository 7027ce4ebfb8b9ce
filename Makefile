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

.PHONY: install demo test test-live bench mutate browser postgresql
install: $(STAMP)

# The browser end-to-end tests drive Debian's Chromium (nothing downloads a browser): as
# root (CI, a fresh machine) it is installed here; otherwise stop at once with the command.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else \
	    echo "make test needs Chromium for the browser tests: run  sudo apt-get install -y chromium"; exit 1; \
	  fi; }

# The storage tests start a PostgreSQL server of their own (tests/support/postgres.py), from
# Debian's postgresql package (its binaries in /usr/lib/postgresql/<version>/bin): as root it
# is installed here; otherwise stop at once with the command.
postgresql:
	@command -v initdb >/dev/null 2>&1 || ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; \
	  else \
	    echo "make test needs PostgreSQL for the storage tests: run  sudo apt-get install -y postgresql"; exit 1; \
	  fi; }

demo: $(STAMP)
	$(BIN)/exoconsole serve --demo

test: $(STAMP) browser postgresql
	$(BIN)/ruff check .
	$(BIN)/mypy
	cd web && node --test tests/
	$(BIN)/python -m pytest

# The live session in the browser alone (real-time loop, E-STOP within 1 s; also in `make test`).
test-live: $(STAMP) browser
	$(BIN)/python -m pytest tests/e2e/test_e2e_live.py

bench: $(STAMP)
	$(BIN)/exoconsole bench --json

# Mutation testing (see README, *Mutation testing*): the supervisor, the state machine and
# the stop sequence — its module, whole, and the ControlLoop methods that start, cut and end
# a stop (the rest of loop.py is the loop's plumbing, whose mutants would each cost a whole
# session run; tests/mutation_score.py selects the same).
STOP_SEQUENCE := 'exocore.runtime.stop_sequence.*' \
	$(foreach f,_handle _supervise _fault _enter_stop _cut _stop_progress _torque_off,\
	  'exocore.runtime.loop.xǁControlLoopǁ$(f)__mutmut_*')
mutate: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,mutate]'
	$(BIN)/mutmut run --max-children 2 'exocore.supervisor.*' 'exocore.runtime.states.*' \
	  $(STOP_SEQUENCE)
	$(BIN)/mutmut results --all true | $(BIN)/python tests/mutation_score.py
