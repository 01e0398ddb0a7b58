# make demo     : install into .venv (created when missing) and run the main job
# make test     : install into .venv; lint (ruff check + format check), typecheck (mypy), then the test suite
#                 (the import-layer check tests/test_layers.py included), slow tests deselected;
#                 pytest-xdist runs the tests on every core (-n auto); -rs lists every skip and its reason
# make test-slow: the slow tests only (CI runs make test, then make test-slow)
# make lint     : ruff check and ruff format --check
# make typecheck: mypy on the packages ([tool.mypy] in pyproject.toml)
# make docs     : build the documentation site into site/ (mkdocs --strict: a broken link fails)
# make bench    : print the filter / controller / env speed figures
# make test-integrations: one venv per ecosystem extra (.venv-torchrl, .venv-benchmarl, .venv-rllib:
#                 they conflict), each running its tests/integrations/ file and docs example
# make test-lowest: a venv of the lowest allowed dependency versions (.ci/constraints-lowest.txt),
#                 running the smoke subset
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

INTEGRATIONS := torchrl benchmarl rllib

.PHONY: install demo lint typecheck test test-slow test-integrations test-lowest docs bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[rl,test,ray,video,docs]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/slass compare --quick --out results/quick
	$(BIN)/slass run --policy mi --robots 3 --seed 0 --out results/run

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

test: lint typecheck
	$(BIN)/python -m pytest -q -rs -n auto --dist worksteal

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -rs -m slow -n auto --dist worksteal

# a venv per integration extra, pinned as tested (.ci/constraints-NAME.txt)
.venv-%/.installed-stamp: pyproject.toml .ci/constraints-%.txt
	test -x .venv-$*/bin/python || $(PY) -m venv .venv-$*
	.venv-$*/bin/python -m pip install -q -c .ci/constraints-$*.txt -e ".[$*]" pytest
	touch $@

test-integrations: $(foreach x,$(INTEGRATIONS),.venv-$(x)/.installed-stamp)
	for x in $(INTEGRATIONS); do .venv-$$x/bin/python -m pytest -q -rs -p no:cacheprovider tests/integrations/test_$$x.py || exit 1; done

.venv-lowest/.installed-stamp: pyproject.toml .ci/constraints-lowest.txt
	test -x .venv-lowest/bin/python || $(PY) -m venv .venv-lowest
	.venv-lowest/bin/python -m pip install -q -c .ci/constraints-lowest.txt -e ".[rl]" pytest
	touch $@

test-lowest: .venv-lowest/.installed-stamp
	.venv-lowest/bin/python -m pytest -q -rs -p no:cacheprovider tests/test_smoke.py tests/test_info_contract.py

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet -d site

bench: $(STAMP)
	$(BIN)/slass bench

clean:
	rm -rf $(VENV) .venv-* results build site *.egg-info
