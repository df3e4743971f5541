# `make run` and `make test` each create .venv and install everything on a fresh machine.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
# threads=2: the main job runs alone, so both cores go to torch (sweeps keep threads=1).
RUN_ARGS ?= env=hopper style=mix_0011 profile=quick threads=2

.PHONY: install ui-deps run test test-long test-ui test-slow test-slurm test-faults bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# The main job (quick profile, embedded MLflow store under mlruns/), after its α = 0 control (the same fine-tune on the
# task alone, by the paper's form), so that its summary line sets the two side by side; CONTROL=0 skips the control.
CONTROL ?= 1
run: $(STAMP)
	test "$(CONTROL)" = 0 || $(PY) -m styleshot.run $(RUN_ARGS) finetune/method=paper reward.alpha=0
	$(PY) -m styleshot.run $(RUN_ARGS)

# Debian's chromium and chromium-driver for the MLflow UI test (apt-get as root, sudo otherwise).
ui-deps:
	@test -x /usr/bin/chromium -a -x /usr/bin/chromedriver || { SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q chromium chromium-driver; }

# Two pytest-xdist workers: each test file, and every test of the shared smoke chain, stays on one worker.
TEST_JOBS ?= 2
test: $(STAMP) ui-deps
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadgroup --durations=15

# The MLflow server and browser check alone (screenshot: test-artifacts/mlflow-ui.png).
test-ui: $(STAMP) ui-deps
	$(PY) -m pytest -q tests/test_server_ui.py

# The end-to-end runs of a minute or more (marked `long`), on the same two workers.
test-long: $(STAMP) ui-deps
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadgroup -m long --durations=15

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# A real one-node SLURM cluster on loopback (tests/slurm/cluster.sh installs Debian's slurm-wlm, slurmdbd, munge and
# mariadb-server where they are missing, starts them and the test stops them): sweeps through hydra/launcher=slurm.
test-slurm: $(STAMP)
	$(PY) -m pytest -q -m slurm tests/test_slurm.py

# A smoke chain killed at five points (SIGKILL and SIGTERM) and rerun; figures in test-artifacts/faults.json.
test-faults: $(STAMP)
	$(PY) -m pytest -q -s -m faults tests/test_faults.py

bench: $(STAMP)
	$(PY) -m styleshot.bench all

clean:
	rm -rf outputs multirun .pytest_cache
