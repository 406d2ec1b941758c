# Quick start: `make run` (the main job) and `make test` (the whole suite). Both set up
# everything on a fresh clone: .venv, the project with its test and envs extras, and Chromium.
# `make test-fast` is the loop after every change: the tests not marked slow (pyproject.toml's
# markers), a few minutes; `make test` (CI's command) runs them all.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

SIGNALK_VERSION := 2.23.0
NODE_STAMP := .node/.installed

.PHONY: run test test-fast lint bench eval docs-results docs-tables system-deps clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,envs]'
	touch $(STAMP)

# Debian's Chromium for the browser tests (Playwright drives it; it never downloads a browser),
# libcairo2 for the PNG copies of the views (CairoSVG loads it), mesa-vulkan-drivers (lavapipe: a
# Vulkan device on the CPU, for the tests marked vulkan), gpsd and gpspipe for the NMEA tests, and
# Node with npm (for signalk-server) where the machine has none.
system-deps:
	@missing=""; \
	command -v chromium >/dev/null 2>&1 || missing="$$missing chromium"; \
	ldconfig -p | grep -q libcairo.so.2 || missing="$$missing libcairo2"; \
	ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || missing="$$missing mesa-vulkan-drivers"; \
	ldconfig -p | grep -q libvulkan.so.1 || missing="$$missing libvulkan1"; \
	command -v gpsd >/dev/null 2>&1 || [ -x /usr/sbin/gpsd ] || missing="$$missing gpsd"; \
	command -v gpspipe >/dev/null 2>&1 || missing="$$missing gpsd-clients"; \
	command -v node >/dev/null 2>&1 || missing="$$missing nodejs"; \
	command -v npm >/dev/null 2>&1 || missing="$$missing npm"; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian's$$missing"; \
	  export DEBIAN_FRONTEND=noninteractive; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$missing < /dev/null; \
	fi

# signalk-server, pinned, in the project's own .node/ (the NMEA tests start it from there).
$(NODE_STAMP): | system-deps
	mkdir -p .node
	cd .node && npm install --save-exact --no-audit --no-fund --loglevel=error signalk-server@$(SIGNALK_VERSION) < /dev/null
	touch $(NODE_STAMP)

run: $(STAMP)
	$(VENV)/bin/taichi-sail ensemble --out runs/default

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

test: $(STAMP) system-deps $(NODE_STAMP) lint
	$(PY) -m pytest -q

test-fast: $(STAMP) system-deps
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(VENV)/bin/taichi-sail bench --out runs/bench

eval: $(STAMP)
	$(VENV)/bin/taichi-sail estimate-eval --jobs 2 --out runs/estimate-eval

# Every measurement whose JSON (or Markdown) is kept under docs/results/, run again, then the docs' tables
# rendered from them (tools/doc_tables.py). Hours of CPU on a 2-core machine; no test runs it. Run it on a
# quiet machine: the loads are recorded with the figures.
RESULTS := docs/results
docs-results: $(STAMP)
	$(VENV)/bin/taichi-sail bench --sizes 10000,100000 --precisions f64,f32 --no-progress --out runs/bench
	cp runs/bench/bench.json $(RESULTS)/bench.json
	$(VENV)/bin/taichi-sail bench --polar --no-progress --out runs/bench-polar
	cp runs/bench-polar/bench_polar.json $(RESULTS)/bench_polar.json
	$(PY) tools/cpu_blocks.py --json $(RESULTS)/cpu_blocks.json
	$(PY) tools/env_throughput.py --sizes 1,1000,10000,100000 --repeats 5 --sync-max 1000 \
	  --out $(RESULTS)/env_throughput.json
	$(PY) tools/env_throughput.py --sizes 10000 --steps 3 --repeats 2 --sync-max 10000 \
	  --out $(RESULTS)/env_throughput_sync10k.json
	for s in 0 1 2; do \
	  $(PY) tools/train_cem.py --seed $$s --minutes 10 --out runs/cem_seed$$s && \
	  cp runs/cem_seed$$s/cem.json $(RESULTS)/cem_seed$$s.json && \
	  $(PY) tools/train_cem.py --evaluate $(RESULTS)/cem_seed$$s.json --out runs/cem_eval$$s && \
	  cp runs/cem_eval$$s/evaluation.json $(RESULTS)/cem_seed$${s}_evaluation.json || exit 1; \
	done
	$(PY) tools/nmea_roundtrip.py --jobs 2 --out runs/nmea-roundtrip
	cp runs/nmea-roundtrip/roundtrip.json $(RESULTS)/nmea_roundtrip.json
	$(PY) tools/acceptance.py --wind 8 --seeds 1,2,3 --duration 3600 --markdown $(RESULTS)/acceptance_8.md
	$(PY) tools/acceptance.py --wind 4 --wind 12 --seeds 1,2,3 --duration 1800 --markdown $(RESULTS)/acceptance_4_12.md
	$(VENV)/bin/taichi-sail ensemble --boats 64 --sweep length=5:12:8 --no-progress --out runs/sweep
	cp runs/sweep/sweep.csv $(RESULTS)/sweep_length.csv
	$(MAKE) docs-tables

# The docs' tables rendered again from docs/results/ (seconds; the tests check that none differs).
docs-tables: $(STAMP)
	$(PY) tools/doc_tables.py --write

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .mypy_cache .node
