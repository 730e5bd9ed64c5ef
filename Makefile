# Two commands on a fresh machine: `make demo` and `make test`. Both set up .venv/ themselves.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DATA ?= ../shared/data

CORE_STAMP := $(VENV)/.core-installed

.PHONY: demo test lint venv bench models docs clean

# `make demo` needs only the core install (no torch); `make test` installs everything
$(CORE_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $(CORE_STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned: a looser spec pulls a multi-GB CUDA build on these machines
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,train,ray,docs]'
	touch $(CORE_STAMP) $(STAMP)

venv: $(STAMP)

demo: $(CORE_STAMP)
	$(BIN)/python -m pitchcal.demo

# the shipped ONNX exports of the embedded model (fp32, and int8 calibrated on synthetic and training real frames)
models: $(STAMP)
	$(BIN)/python -m pitchcal.models.quantize --real $(DATA)/real-kp32

lint: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/mypy

test: $(STAMP) lint docs
	$(BIN)/python -m pytest -n 2 -q

# the documentation site, warnings as errors (build/site)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -q -d build/site

bench: $(STAMP)
	$(BIN)/python bench/evaluate_speed.py --data $(DATA)

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
