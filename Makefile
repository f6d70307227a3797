# Two commands for a newcomer: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test install clean bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/hwrom demo

# Two workers: the tests that start real processes run one after another on one of them (they share
# the machine's ports and cores), the in-process tests on the other (tests/conftest.py).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

# Each benchmark prints its figures beside its target and floor and writes bench-results/<name>.json.
bench: $(STAMP)
	$(BIN)/hwrom bench auction --robots 10,30,60
	$(BIN)/hwrom bench startup --robots 1,20,100
	$(BIN)/hwrom bench formation
	$(BIN)/hwrom bench quality
	$(BIN)/hwrom bench world --robots 100,1000

clean:
	rm -rf $(VENV) build *.egg-info
