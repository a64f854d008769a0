# Two entry points for a fresh machine: `make demo` (the main job) and `make test`.
# Each creates the virtual environment on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= out

.PHONY: demo test test-all bench docs clean

$(BIN)/activate: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(BIN)/activate

demo: $(BIN)/activate
	$(BIN)/cellgrip demo --out $(OUT)

# the fast suite and the wheel-install check (tests/test_install.py, marked slow and install)
test: $(BIN)/activate
	$(BIN)/python -m pytest -q -n 2 -m "not slow or install"

test-all: $(BIN)/activate
	$(BIN)/python -m pytest -q -n 2

bench: $(BIN)/activate
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b; done

docs: $(BIN)/activate
	$(BIN)/mkdocs build --strict --site-dir $(OUT)/site

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
