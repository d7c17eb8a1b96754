# isfgrasp: `make demo` plans grasps on the built-in object; `make test` runs lint, types, tests.
PYTHON ?= python3
VENV ?= .venv
BIN = $(VENV)/bin

.PHONY: install demo test bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,sim,batch]'
	touch $@

install: $(BIN)/.installed

demo: install
	$(BIN)/isfgrasp demo -o grasps.json --image grasps.png

test: install
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/pytest -q

bench: install
	$(BIN)/python benchmarks/bench_plan.py

clean:
	rm -rf $(VENV) grasps.json grasps.png .pytest_cache .mypy_cache .ruff_cache
