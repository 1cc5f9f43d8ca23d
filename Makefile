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

lint: $(STAMP)
	$(BIN)/ruff check $(PACKAGES) tests bench tools

# mypy sees the packages under their installed names (twinslam.<folder>) through a link tree.
typecheck: $(STAMP)
	@rm -rf build/typecheck && mkdir -p build/typecheck/twinslam
	@for p in $(PACKAGES); do ln -s ../../../$$p build/typecheck/twinslam/$$p; done
	cd build/typecheck && ../../$(BIN)/mypy --strict --config-file ../../pyproject.toml \
		$(addprefix -p twinslam.,$(PACKAGES))

pytest: $(STAMP)
	$(BIN)/pytest

slow: $(STAMP)
	$(BIN)/pytest -m slow

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build .mypy_cache .ruff_cache .pytest_cache
