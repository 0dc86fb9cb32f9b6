# Two commands set everything up on a fresh machine:  make install  &&  make test
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
# The CPU wheel of torch (on these machines it lies on disk); override for a CUDA build:
#   make install TORCH_SPEC='torch==2.13.0 --index-url https://download.pytorch.org/whl/cu124'
TORCH_SPEC ?= torch==2.13.0

.PHONY: install test test-slow lint demo data clean

install:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_SPEC)
	$(PY) -m pip install -q -e '.[test,dev,cluster]'
	@echo "installed: $(VENV)/bin/alfredmat"

test:
	$(PY) -m pytest

test-slow:
	$(PY) -m pytest -m slow

lint:  ## ruff (configured in pyproject.toml)
	$(VENV)/bin/ruff check alfredmat tests

demo:
	$(VENV)/bin/alfredmat demo

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
