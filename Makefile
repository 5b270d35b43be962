# mvpt: `make demo` and `make test` set everything up on a fresh Debian 12 machine.
SHELL := bash
VENV := .venv
BIN := $(VENV)/bin
PYTEST_ARGS ?=

.PHONY: help setup demo test lint format bench clean distclean
.DEFAULT_GOAL := help

help:
	@echo "make setup    libLLVM >= 16, $(VENV), pip install -e '.[dev]' (idempotent)"
	@echo "make demo     render the demo into demo-out/"
	@echo "make test     ruff check, ruff format --check, scripts/test.sh (PYTEST_ARGS=...: one pytest run)"
	@echo "make lint     ruff check + format check"
	@echo "make format   ruff format + ruff check --fix"
	@echo "make bench    bench/run_all.py"
	@echo "make clean    remove outputs and caches (distclean: also $(VENV))"

setup:
	@scripts/setup.sh

demo: setup
	$(BIN)/mvpt demo --out demo-out

test: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	scripts/test.sh $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	$(BIN)/python bench/run_all.py

clean:
	rm -rf demo-out out .pytest_cache .ruff_cache bench/cache
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
