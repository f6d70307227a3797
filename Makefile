# Two commands for a newcomer: `make demo` and `make test`.
# Every python3.1x from 3.11 to 3.13 (pyproject's range) that runs here, newest first: on PATH, or under
# pyenv (whose shims on PATH run only the version pyenv has selected). Choose
# one with `make PYTHON=python3.13 install` (a new one needs `make clean` first).
FIND_PYTHONS = for v in 13 12 11; do \
	  for py in python3.$$v $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.$$v*/bin/python3.$$v; do \
	    if $$py -c '' >/dev/null 2>&1; then command -v $$py; break; fi; \
	  done; \
	done
PYTHONS := $(shell $(FIND_PYTHONS))
# The default is the newest.
ifeq ($(origin PYTHON),undefined)
PYTHON := $(or $(firstword $(PYTHONS)),python3)
endif
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-pythons install clean bench docs browser

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e '.[test,docs]'
	touch $(STAMP)

# Our own sources compiled to bytecode once (pip does it for what it installs, not for an editable
# install): with PYTHONDONTWRITEBYTECODE set, as on these machines, every robot process compiled them
# again at its start. Only changed files are compiled again.
SOURCES := schemas hwrom_net robot_agent world_server hwrom

install: $(STAMP)
	@$(BIN)/python -m compileall -q $(SOURCES)

demo: install
	$(BIN)/hwrom demo

# The browser tests (tests/view) drive Debian's chromium through Playwright (Playwright's own browser
# download is not reachable everywhere): installed with apt as root when missing, silent when present.
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
		echo "chromium missing (apt-get install chromium as root): the browser tests will be skipped"

# Two pytest runs side by side, one per core: the tests that start real processes, one after another
# (they share the machine's cores, and some find their robots by id on the whole machine), and the
# in-process tests, whose output follows when both are done. Either failing fails the target.
test: install browser
	@$(BIN)/python -m pytest -q -m "not processes" -p no:cacheprovider > .pytest-inprocess.log 2>&1 & pid=$$!; \
	$(BIN)/python -m pytest -q -m processes; a=$$?; \
	wait $$pid; b=$$?; echo "--- in-process tests:"; cat .pytest-inprocess.log; exit $$(( a || b ))

# The in-process suite on every interpreter of PYTHONS, each in its own venv (.venv-3.X); not part of
# `make test`, which stays on one. Prints one line per interpreter and fails if any failed.
test-pythons:
	@rc=0; summary=""; for py in $(PYTHONS); do \
	  v=$$($$py -c 'import sys; print("%d.%d" % sys.version_info[:2])'); \
	  $(MAKE) --no-print-directory VENV=.venv-$$v PYTHON=$$py install > .pytest-$$v.log 2>&1 && \
	  .venv-$$v/bin/python -m pytest -q -m "not processes" -p no:cacheprovider >> .pytest-$$v.log 2>&1; \
	  code=$$?; [ $$code -eq 0 ] || rc=1; \
	  summary="$$summary\n$$v ($$py): $$(tail -n 1 .pytest-$$v.log) (exit $$code, log .pytest-$$v.log)"; \
	done; printf "$$summary\n"; exit $$rc

# Each benchmark prints its figures beside its target and floor and writes bench-results/<name>.json.
bench: install
	$(BIN)/hwrom bench auction --robots 10,30,60
	$(BIN)/hwrom bench startup --robots 1,20,100
	$(BIN)/hwrom bench formation
	$(BIN)/hwrom bench quality
	$(BIN)/hwrom bench world --robots 100,1000,5000

# The docs site (mkdocs, material theme) into site/; its reference pages are generated from the code.
docs: install
	$(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) .venv-3.* build dist *.egg-info site
