# aftc -- every target creates the virtual environment and installs what it needs.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
AFTC   := $(VENV)/bin/aftc
OUT    ?= out/paper
STAMP  := $(VENV)/.installed-dev

.PHONY: demo test codegen check-generated verify embedded memcheck bench clean help

help:
	@echo "make demo             reproduce the paper's example into $(OUT) and print a summary"
	@echo "make test             run the test suite"
	@echo "make codegen          regenerate every model folder in generated/ from its manifest"
	@echo "make check-generated  regenerate into a temporary folder and fail on any difference"
	@echo "make verify           compiled versus symbolic, as a table"
	@echo "make embedded         every generated model's firmware on the host and a Cortex-M4F (QEMU), checked"
	@echo "make memcheck         sanitizers, valgrind, cppcheck and a short fuzz run over every generated model"
	@echo "make bench            the speed benchmarks of benchmarks/"

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,tune]'
	touch $@

demo: $(STAMP)
	$(AFTC) reproduce --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q

codegen: $(STAMP)
	$(AFTC) codegen --out generated --all --quiet

check-generated: $(STAMP)
	$(AFTC) codegen --check generated --all

verify: $(STAMP)
	$(AFTC) verify
	$(AFTC) verify --switch implicit --simd-trajectories 0

embedded: $(STAMP)
	$(AFTC) embedded --generated generated --report build/embedded/report.json

memcheck: $(STAMP)
	$(AFTC) memcheck --generated generated --fuzz-seconds 15 --report build/memcheck/report.json

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,tune,bench]'
	$(PY) benchmarks/run.py

clean:
	rm -rf out build .pytest_cache
