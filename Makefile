# Two commands for a newcomer: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test install clean bench docs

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

# Two pytest runs side by side, one per core: the tests that start real processes, one after another
# (they share the machine's cores, and some find their robots by id on the whole machine), and the
# in-process tests, whose output follows when both are done. Either failing fails the target.
test: install
	@$(BIN)/python -m pytest -q -m "not processes" -p no:cacheprovider > .pytest-inprocess.log 2>&1 & pid=$$!; \
	$(BIN)/python -m pytest -q -m processes; a=$$?; \
	wait $$pid; b=$$?; echo "--- in-process tests:"; cat .pytest-inprocess.log; exit $$(( a || b ))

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
	rm -rf $(VENV) build *.egg-info site
