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

.PHONY: FORCE venv kernels test lint format mypy demo eval eval-range studies bench bench-quick templates soundness overload clean

# The stamp alone does not prove an install: when the package does not import from the venv (no
# PYTHONPATH) or a console script is missing (e.g. a pip run uninstalled the editable install),
# the stamp rule runs again and repairs it.
INSTALL_OK := $(shell test -x $(VENV)/bin/autotight-replay && test -x $(VENV)/bin/stereo_localizer \
	&& env -u PYTHONPATH $(PY) -c 'import autotight_ros, msg_adapters' 2>/dev/null && echo yes)
ifneq ($(INSTALL_OK),yes)
$(STAMP): FORCE
endif
FORCE:

# A .venv that is a symlink (to another checkout's venv) belongs to that checkout: nothing here
# installs into it or touches its stamp (a fresh clone's requirements.txt is newer than that stamp).
$(STAMP): requirements.txt
	test -L $(VENV) || test -x $(PY) || $(PYTHON_SYS) -m venv $(VENV)
	test -L $(VENV) || $(PY) -m pip install --quiet --upgrade pip
	test -L $(VENV) || $(PY) -m pip install --quiet -r requirements.txt
	# console scripts (nodes, autotight-learn/-bag/-replay) on $(VENV)/bin; sources stay editable.
	test -L $(VENV) || $(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	# the nodes' --help texts (the kernels: the kernels target, or the demo beside its simulation)
	test -L $(VENV) || $(PY) -m autotight_ros.nodes.entry --write-help-cache
	test -L $(VENV) || touch $(STAMP)

# install, then the numba kernels of both nodes (docs/robot.md, "First run")
venv: $(STAMP) kernels

# compile the numba kernels into the kernel cache, one process per kernel group (2 cores: 2 at a
# time); groups already compiled by these sources are skipped (precompile --force: all);
# NODES=stereo|range: only that node's kernels; OPT=1|2|3|max: LLVM level (default 1)
NODES ?=
OPT ?=
kernels: $(STAMP)
	$(PY) -m autotight_ros.estimators.precompile $(if $(NODES),--nodes $(NODES)) $(if $(OPT),--opt $(OPT))

test: kernels
	$(PY) -m pytest -q test

# ruff (lint + format check) and mypy, configured in pyproject.toml; CI runs this before the tests
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# rewrite the tree: safe autofixes first, then the formatter (its layout is the final one)
format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .
	$(PY) tools/check_imports.py

mypy: $(STAMP)
	$(VENV)/bin/mypy

# the demo compiles missing kernels itself, in background processes beside its simulation
demo: $(STAMP)
	$(PY) -m autotight_ros.bags.demo --out $(OUT)/demo

# autotight-eval (same main as the console script); CLUSTER=tcp://HOST:PORT, WORKERS=1 for in-process
CLUSTER ?= local
WORKERS ?=
eval: kernels
	$(PY) -m autotight_ros.bags.evaluate --datasets ../shared/datasets --out $(OUT)/eval \
		--cluster $(CLUSTER) $(if $(WORKERS),--workers $(WORKERS))

# range-only tables on identical node windows: robust on/off, calibration, scipy and RANSAC peers
eval-range: kernels
	$(PY) -m autotight_ros.bags.range_robust_eval --datasets ../shared/datasets --out $(OUT)/eval-range

# paper 001-style tightness maps and the paper 000 fig 7 scaling study, as Dask tasks
STUDIES := tools/results/studies
studies: kernels
	$(PY) -m autotight_ros.studies.cli tightness --problem wahba --grid noise=0.1:10:5,distance=1:10:5 \
		--trials 20 --out $(STUDIES) --cluster $(CLUSTER) $(if $(WORKERS),--workers $(WORKERS))
	$(PY) -m autotight_ros.studies.cli tightness --problem range-only --grid noise=0.01:1:5,distance=1:30:5 \
		--trials 20 --out $(STUDIES) --cluster $(CLUSTER) $(if $(WORKERS),--workers $(WORKERS))
	$(PY) -m autotight_ros.studies.cli scaling --sizes 1 2 5 10 20 --out $(STUDIES) \
		--cluster $(CLUSTER) $(if $(WORKERS),--workers $(WORKERS))

bench: kernels
	$(PY) -m benchmarks.run --out benchmarks/results

bench-quick: kernels
	$(PY) -m benchmarks.run --quick --out $(OUT)/bench-quick

templates: kernels
	$(PY) -m autotight_ros.learning.cli wahba --out config/templates
	$(PY) -m autotight_ros.learning.cli range-only --lifting z --out config/templates
	$(PY) -m autotight_ros.learning.cli range-only --lifting y --out config/templates
	$(PY) -m autotight_ros.learning.cli range-tls --out config/templates

soundness: kernels
	$(PY) tools/soundness_at_scale.py --n 10000 --node-n 1000 --out tools/results/soundness_10k.json --readme docs/results.md
	$(PY) tools/range_robust_soundness.py --n 300 --out tools/results/range_robust_soundness.json

overload: kernels
	$(PY) tools/overload.py --seconds 30 --out tools/results/overload_30s.json

clean:
	rm -rf build install log $(OUT) .pytest_cache
