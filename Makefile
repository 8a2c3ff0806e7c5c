# Radiosity Bake — developer commands. Everything runs in .venv (made by `make venv`).
#
#   make test          the whole pytest suite (what .ci/run calls)
#   make demo          bake a Cornell box, write out/cornell_baked.blend, out/report.json, out/cornell.png
#   make build         validate the manifest and build dist/radiosity_bake-<ver>-<platform>.zip
#   make wheels        download the embreex wheels the manifest lists into wheels/
#   make bench-solver  the solver benchmark
#   make test-cornell  just the two Cornell-vs-Cycles add-on bakes (~1 min; also in make test)
#   make bench-scale   time and peak memory vs triangle count (issue 7 sizes 4k/11k/47k/192k: SCALE_ARGS="--sizes 1 3 13 53 --cells 16", ~8 min)
#   make bench-scale-cycles  the scaling interior's in-view error, ours and Cycles' (SCALE_CYCLES_ARGS="--rooms 53", ~1 h with its reference)
#   make bench         error vs time against Cycles (docs/benchmarks.md); BENCH_ARGS=--quick for a smoke run
#   make test-bpy42    the Blender tests under bpy 4.2 LTS (second venv, .venv-bpy42)
#   make texture-reference  the Cycles image-bake reference of the Cornell lightmaps (~1 h of 2 cores)
#   make bench-texture the 1024^2 Cornell floor lightmap vs Cycles' image bake (docs/benchmarks.md)
#   make test-lightmaps the lightmap tests including the slow Cornell one against Cycles
#   make fuzz          the property tests over random scenes with many examples (FUZZ_EXAMPLES)

PYTHON ?= python3.11
VENV   ?= .venv
PY      = $(VENV)/bin/python

BPY_VERSION     = 5.0.1
BPY42_VERSION   = 4.2.23
VENV42          = .venv-bpy42
REQUIREMENTS    = "numpy>=1.26,<2" "embreex==4.4.0.post1" pytest hypothesis

.PHONY: venv venv-bpy42 wheels build test test-blender test-solver test-bpy42 demo bench-solver fuzz clean

venv: $(VENV)/.stamp-bpy-$(BPY_VERSION) $(VENV)/.stamp-hypothesis

$(VENV)/.stamp-bpy-$(BPY_VERSION):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet "bpy==$(BPY_VERSION)" $(REQUIREMENTS)
	touch $@

# venvs made before hypothesis joined REQUIREMENTS get it here
$(VENV)/.stamp-hypothesis: $(VENV)/.stamp-bpy-$(BPY_VERSION)
	$(PY) -m pip install --quiet hypothesis
	touch $@

venv-bpy42: $(VENV42)/.stamp-bpy-$(BPY42_VERSION)

$(VENV42)/.stamp-bpy-$(BPY42_VERSION):
	$(PYTHON) -m venv $(VENV42)
	$(VENV42)/bin/python -m pip install --quiet "bpy==$(BPY42_VERSION)" $(REQUIREMENTS)
	touch $@

wheels: venv
	$(PY) tools/ext.py wheels

build: venv wheels
	$(PY) tools/ext.py build

test: venv wheels
	$(PY) -m pytest tests

test-solver: venv
	$(PY) -m pytest tests --ignore=tests/blender

test-blender: venv wheels
	$(PY) -m pytest tests/blender

test-bpy42: venv-bpy42 wheels
	$(VENV42)/bin/python -m pytest tests/blender

demo: venv wheels
	$(PY) tools/demo.py

FUZZ_EXAMPLES ?= 300
fuzz: venv
	HYPOTHESIS_PROFILE=fuzz FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest tests/solver/test_fuzz.py

bench-solver: venv
	$(PY) tests/benchmarks/bench_solver.py

.PHONY: bench-scale
bench-scale: venv
	$(PY) tests/benchmarks/bench_scale.py $(SCALE_ARGS)

.PHONY: bench-scale-cycles
bench-scale-cycles: venv
	$(PY) tests/benchmarks/bench_scale_cycles.py $(SCALE_CYCLES_ARGS)

.PHONY: bench
BENCH_ARGS ?= --docs
bench: venv
	$(PY) -m pip install --quiet matplotlib
	$(PY) tests/benchmarks/run.py $(BENCH_ARGS)

clean:
	rm -rf dist out tests/.cache

.PHONY: texture-reference bench-texture test-lightmaps
texture-reference: venv
	$(PY) tests/references/make_texture_reference.py

test-lightmaps: venv wheels
	RADIOSITY_SLOW_TESTS=1 $(PY) -m pytest tests/blender/test_bl_texture.py -s

.PHONY: test-cornell
test-cornell: venv wheels
	$(PY) -m pytest tests/blender/test_bl_cornell.py -s -rxX

bench-texture: venv wheels
	$(PY) tests/benchmarks/bench_texture.py
