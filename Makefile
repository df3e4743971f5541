# `make run` and `make test` each create .venv and install everything on a fresh machine.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
# threads=2: the main job runs alone, so both cores go to torch (sweeps keep threads=1).
RUN_ARGS ?= env=hopper style=mix_0011 profile=quick threads=2

.PHONY: install run test test-slow bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# The main job (quick profile, embedded MLflow store under mlruns/).
run: $(STAMP)
	$(PY) -m styleshot.run $(RUN_ARGS)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) -m styleshot.bench all

clean:
	rm -rf outputs multirun .pytest_cache
