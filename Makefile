# make demo : install into .venv (created when missing) and run the main job
# make test : install into .venv and run the test suite
# make bench: print the filter / controller / env speed figures
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: install demo test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[rl,test,ray]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/slass compare --quick --out results/quick
	$(BIN)/slass run --policy mi --robots 3 --seed 0 --out results/run

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/slass bench

clean:
	rm -rf $(VENV) results build *.egg-info
