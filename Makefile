# The two README commands are `make demo` (main job) and `make test` (all tests).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out/demo

.PHONY: setup demo test test-unit lint bench bench-before-after clean

setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh $(OUT)

test: setup
	bash scripts/test.sh

# the unit tier only (no process, namespace or ROS graph: tests/conftest.py), without the lint
test-unit: setup
	$(PY) -m pytest tests -m unit -n 2 -q

lint: setup
	bash scripts/lint.sh

bench:
	bash scripts/setup.sh --bench
	$(PY) bench/run_benchmarks.py --write BENCHMARKS.md

# before / after columns against an earlier revision, from one run (bench/before_after.py; <= 25 min)
REV ?= HEAD~1
bench-before-after: setup
	$(PY) bench/before_after.py --before $(REV)

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log out
