# skelcache: one-command setup, the main job on the built-in character, every test, every bench.
#
#   make demo    set everything up from scratch, then run the main job on the built-in character
#   make test    set everything up, then run every test (Rust, Python, and Blender importing rigs)
#   make fuzz    fuzz the Rust readers for longer than make test does (FUZZ_SECONDS, FUZZ_SEED)
#   make wheel   the wheel a pipeline or a farm image installs (target/wheels/)
#
# Setup is a project-local Python environment (.venv, from PyPI: requirements.txt) and the Python
# package with its native module built into .venv (maturin develop --release): the console script
# that `make demo` runs. `make test` adds the test requirements (requirements-dev.txt) and builds the
# bare Rust binary through `cargo test`; `make binary` builds it alone. Cargo.toml names the features
# the builds share, so the dependencies are compiled once for all of them. It honours CARGO_TARGET_DIR.

PYTHON ?= python3
VENV := .venv
VENV_ABS := $(abspath $(VENV))
BLENDER_VENV := .venv-blender
PY := $(VENV)/bin/python
TARGET_DIR := $(or $(CARGO_TARGET_DIR),target)
BIN := $(TARGET_DIR)/release/skelcache
SKELCACHE := $(VENV)/bin/skelcache
DEMO := out/demo

.PHONY: setup venv dev-venv bench-venv blender-venv blender-extension wheel build binary player chromium qemu demo test fuzz bench clean-venv

setup: venv build player

# The report's 3D player: three.js and web/src/player.js bundled (esbuild, both from npm) into the
# script the report inlines; rebuilt when the sources or the lock file change.
PLAYER_BUNDLE := python/skelcache/review/player.bundle.js
player: $(PLAYER_BUNDLE)

$(PLAYER_BUNDLE): web/package.json web/package-lock.json web/src/player.js
	cd web && npm ci --no-audit --no-fund --loglevel=error && npm run --silent build

# Headless Chromium for the report's tests (Debian's package), installed when missing.
chromium:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core; }

# qemu's user-mode x86-64 emulator (Debian's qemu-user): the test that the build runs on a CPU
# without AVX2 runs the binary on an emulated older CPU.
qemu:
	@command -v qemu-x86_64 >/dev/null 2>&1 || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends qemu-user; }

# The environment is rebuilt when the requirements change.
venv: $(VENV)/.requirements-installed
dev-venv: $(VENV)/.dev-requirements-installed
bench-venv: $(VENV)/.bench-requirements-installed

# Blender (the bpy wheel) in its own environment, for the tests that import rig stages into it.
blender-venv: $(BLENDER_VENV)/.requirements-installed

$(BLENDER_VENV)/.requirements-installed: requirements-blender.txt
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BLENDER_VENV)/bin/python -m pip install --quiet -r requirements-blender.txt
	touch $@

# The wheel a pipeline or a farm image installs (pip install target/wheels/skelcache-*.whl):
# manylinux, abi3 (CPython 3.11 and later, Blender's too), the baseline x86-64 target with our own
# hot kernels chosen at run time (src/cpu.rs), the schema and the validators inside. Built with the
# same profile and features as `make build`, so after it the wheel is a relink.
WHEEL_DIR := $(TARGET_DIR)/wheels

wheel: venv player
	rm -rf $(WHEEL_DIR) && mkdir -p $(WHEEL_DIR)
	VIRTUAL_ENV=$(VENV_ABS) $(VENV)/bin/maturin build --release --quiet -i $(PY) -o $(WHEEL_DIR)
	@ls $(WHEEL_DIR)/skelcache-*.whl

# The Blender add-on (dcc/blender) as an extension zip, the wheel above bundled: install it with
# Preferences > Get Extensions > Install from Disk.
BLENDER_EXTENSION := $(TARGET_DIR)/blender/skelcache-blender.zip

blender-extension: wheel
	rm -rf $(TARGET_DIR)/blender && mkdir -p $(TARGET_DIR)/blender
	$(PY) dcc/blender/build_extension.py $(WHEEL_DIR)/skelcache-*.whl -o $(BLENDER_EXTENSION)

$(VENV)/.requirements-installed: requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $@

$(VENV)/.dev-requirements-installed: requirements-dev.txt $(VENV)/.requirements-installed
	$(PY) -m pip install --quiet -r requirements-dev.txt
	touch $@

$(VENV)/.bench-requirements-installed: requirements-bench.txt $(VENV)/.dev-requirements-installed
	$(PY) -m pip install --quiet -r requirements-bench.txt
	touch $@

build: venv
	VIRTUAL_ENV=$(VENV_ABS) $(VENV)/bin/maturin develop --release --quiet

binary:
	cargo build --release

# The main job on the built-in character: convert it to a rig, edit it as a DCC would (an override
# layer that raises the left arm and slows the motion 1.5x), bake the edit with its detail, validate.
demo: setup
	$(SKELCACHE) synth --out $(DEMO)
	$(SKELCACHE) convert $(DEMO)/character.pc2 --topology $(DEMO)/character.obj --skeleton $(DEMO)/truth.json -o $(DEMO)/rig.usdc
	$(PY) -m skelcache.examples edit $(DEMO)/rig.usdc $(DEMO)/edit.usda --joint l_shoulder --degrees 60 --slowdown 1.5
	$(SKELCACHE) bake $(DEMO)/edit.usda -o $(DEMO)/edit_baked.usdc
	$(SKELCACHE) bake $(DEMO)/rig.usdc -o $(DEMO)/unedited_baked.pc2
	$(SKELCACHE) validate $(DEMO)/rig.usdc
	$(SKELCACHE) validate $(DEMO)/edit_baked.usdc
	$(SKELCACHE) report $(DEMO)/rig.usdc --input $(DEMO)/character.pc2 --topology $(DEMO)/character.obj --edit $(DEMO)/edit.usda -o $(DEMO)/report.html
	@echo "results in $(DEMO)/: rig.usdc (rig + detail model), edit.usda (the edit layer),"
	@echo "  edit_baked.usdc (the edit baked with its detail), unedited_baked.pc2 (the rig baked as converted),"
	@echo "  report.html (the review report: open it in a browser)"

# pytest's own exit code: 5, no test collected, fails CI as a failing test does.
# `cargo test` builds the binary the Python tests run beside the console script.
test: setup dev-venv blender-venv blender-extension chromium qemu
	cargo test --release
	SKELCACHE_BIN=$(abspath $(BIN)) SKELCACHE_BLENDER_PYTHON=$(abspath $(BLENDER_VENV))/bin/python \
	  SKELCACHE_BLENDER_EXTENSION=$(abspath $(BLENDER_EXTENSION)) \
	  SKELCACHE_WHEEL=$$(ls $(abspath $(WHEEL_DIR))/skelcache-*.whl) \
	  $(PY) -m pytest tests/python -q

# The readers fuzzed for longer than `make test` does (tests/fuzz_readers.rs): FUZZ_SECONDS (600)
# or FUZZ_INPUTS inputs from FUZZ_SEED (random, printed); FUZZ_READERS=gltf,bvh keeps some readers,
# FUZZ_REPLAY=gltf:1234 (with the seed) reruns one input.
fuzz:
	cargo test --release --test fuzz_readers long_fuzz_run -- --ignored --nocapture

# Every bench prints one row of figures per case, peers side by side; add each new bench here: a cargo
# example to BENCHES, a script under bench/ (run with the .venv's Python) to PY_BENCHES.
# docs/BENCHMARKS.md holds the commands and the figures of a run.
BENCHES := bench_io bench_dif
PY_BENCHES := bench/ablation.py bench/bake_vs_pxr.py bench/batch_throughput.py bench/blender_live.py bench/convert_speed.py bench/detail_vs_gpy.py bench/given_skeleton.py bench/report_size.py bench/rig_vs_dembones.py bench/stage_size.py

bench: setup bench-venv binary blender-venv blender-extension
	@for b in $(BENCHES); do cargo run --release --quiet --example $$b || exit $$?; done
	@for s in $(PY_BENCHES); do echo "== $$s"; \
	  CARGO_TARGET_DIR=$(abspath $(TARGET_DIR)) $(PY) $$s || exit $$?; done

clean-venv:
	rm -rf $(VENV) $(BLENDER_VENV)
