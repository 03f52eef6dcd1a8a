# arcgen: `make build` sets everything up, `make test` checks it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
MODELS := $(wildcard examples/*.yaml)

.PHONY: build test test-fast bench figures daq mcu lint clean

build: $(STAMP)
	@for model in $(MODELS); do $(BIN)/arcgen build $$model || exit 1; done
	@for model in $(MODELS); do $(BIN)/arcgen build $$model --out generated/float --precision float || exit 1; done
	@for model in $(MODELS); do $(BIN)/arcgen plant $$model --out generated || exit 1; done
	@$(MAKE) --no-print-directory -C examples/daq all

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[test]"
	touch $(STAMP)

# every test, one worker process per core, each test file in one worker (its fixtures and folders)
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

# the tests not marked slow (tests/conftest.py): under a minute of CPU
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

bench: $(STAMP)
	$(BIN)/python bench/run.py

# every figure and simulated number README.md and docs/ quote, regenerated into docs/figures/ and
# compared with the pages (docs/figures.py; minutes of CPU)
figures: $(STAMP)
	$(BIN)/python docs/figures.py

# MODEL=path/to/model.yaml (default: the swing arm), read from where make is run
daq: $(STAMP)
	@$(MAKE) --no-print-directory -C examples/daq run $(if $(MODEL),MODEL=$(abspath $(MODEL)))

mcu: $(STAMP)
	@$(MAKE) --no-print-directory -C examples/mcu run $(if $(MODEL),MODEL=$(abspath $(MODEL)))

lint: $(STAMP)
	$(BIN)/ruff check arcgen tests bench

clean:
	rm -rf $(VENV) build *.egg-info
