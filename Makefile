# make demo     : install into .venv (created when missing) and run the main job
# make test     : install into .venv; lint (ruff check + format check), then the test suite
#                 (the import-layer check tests/test_layers.py included), slow tests deselected;
#                 pytest-xdist runs the tests on every core (-n auto); -rs lists every skip and its reason
# make test-slow: the slow tests only (CI runs make test, then make test-slow)
# make lint     : ruff check and ruff format --check
# make bench    : print the filter / controller / env speed figures
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: install demo lint test test-slow bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[rl,test,ray,video]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/slass compare --quick --out results/quick
	$(BIN)/slass run --policy mi --robots 3 --seed 0 --out results/run

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q -rs -n auto --dist worksteal

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -rs -m slow -n auto --dist worksteal

bench: $(STAMP)
	$(BIN)/slass bench

clean:
	rm -rf $(VENV) results build *.egg-info
