# The two README commands are `make demo` (main job) and `make test` (all tests).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out/demo

.PHONY: setup demo test lint bench clean

setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh $(OUT)

test: setup
	bash scripts/test.sh

lint: setup
	$(VENV)/bin/ruff check .
	cd ros2_ws/src/rtds_core && MYPYPATH=. ../../../$(VENV)/bin/mypy --strict -p rtds_core

bench:
	bash scripts/setup.sh --bench
	$(PY) bench/run_benchmarks.py --write BENCHMARKS.md

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log out
