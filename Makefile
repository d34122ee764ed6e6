# autotight_ros: every target creates .venv (pinned dependencies) when missing.
PYTHON_SYS ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out
# DDS traffic stays on this machine; each make run picks its own domain unless one is given.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= $(shell $(PYTHON_SYS) -c 'import random; print(random.randint(1, 100))')
export PYTHONPATH := $(CURDIR)$(if $(PYTHONPATH),:$(PYTHONPATH))
export MPLBACKEND := Agg
# Tiny dense problems: BLAS threads only add contention on a 2-core machine.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: venv test demo eval bench bench-quick templates soundness overload clean

$(STAMP): requirements.txt
	test -x $(PY) || $(PYTHON_SYS) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	# console scripts (nodes, autotight-learn/-bag/-replay) on $(VENV)/bin; sources stay editable.
	# Skipped where .venv is a symlink to another checkout's venv (it would point that venv here).
	test -L $(VENV) || $(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q test

demo: $(STAMP)
	$(PY) -m autotight_ros.bags.demo --out $(OUT)/demo

eval: $(STAMP)
	$(PY) -m autotight_ros.bags.evaluate --datasets ../shared/datasets --out $(OUT)/eval

bench: $(STAMP)
	$(PY) -m benchmarks.run --out benchmarks/results

bench-quick: $(STAMP)
	$(PY) -m benchmarks.run --quick --out $(OUT)/bench-quick

templates: $(STAMP)
	$(PY) -m autotight_ros.learning.cli wahba --out config/templates
	$(PY) -m autotight_ros.learning.cli range-only --lifting z --out config/templates
	$(PY) -m autotight_ros.learning.cli range-only --lifting y --out config/templates

soundness: $(STAMP)
	$(PY) tools/soundness_at_scale.py --n 10000 --node-n 1000 --out tools/results/soundness_10k.json --readme README.md

overload: $(STAMP)
	$(PY) tools/overload.py --seconds 30 --out tools/results/overload_30s.json

clean:
	rm -rf build install log $(OUT) .pytest_cache
