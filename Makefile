# The two commands of the README: `make demo` and `make test`.  Each creates .venv on first use
# and installs the project into it (editable, with the test extra).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := frontend sim ekf graph compare

.PHONY: demo test lint typecheck pytest bench slow clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/twinslam demo

test: lint typecheck pytest

LINTED := $(PACKAGES) tests bench tools

lint: $(STAMP)
	$(BIN)/ruff check $(LINTED)

# mypy sees the packages under their installed names (twinslam.<folder>) through a link tree,
# and beside them tests/ (as tests.*, with the relaxations of pyproject's override) and bench/
# (whose scripts import each other by their bare names, hence bench on the search path) and tools/.
TYPECHECKED := twinslam tests bench tools

typecheck: $(STAMP)
	@rm -rf build/typecheck && mkdir -p build/typecheck/twinslam
	@for p in $(PACKAGES); do ln -s ../../../$$p build/typecheck/twinslam/$$p; done
	@for d in $(filter-out twinslam,$(TYPECHECKED)); do ln -s ../../$$d build/typecheck/$$d; done
	cd build/typecheck && MYPYPATH=bench ../../$(BIN)/mypy --strict --explicit-package-bases \
		--config-file ../../pyproject.toml $(TYPECHECKED)

pytest: $(STAMP)
	$(BIN)/pytest

slow: $(STAMP)
	$(BIN)/pytest -m slow

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build .mypy_cache .ruff_cache .pytest_cache
