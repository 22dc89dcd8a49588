# The two README commands.  Each bootstraps its own pinned virtual environment.
#   make demo   render the embedded default scene, write images and a report to out/demo
#   make test   run the test suite (what .ci/run calls)
#   make dist   build the extension zips (one per platform, with its OpenEXR wheel) into dist/
PYTHON ?= python3.11
VENV   := .venv
STAMP  := $(VENV)/.requirements-installed

.PHONY: demo test bench venv dist wheels
venv: $(STAMP)

$(STAMP): requirements.txt
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found: install Python 3.11 with venv"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python . demo --output out/demo

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

bench: $(STAMP)
	for b in bench/bench_*.py; do $(VENV)/bin/python $$b || exit 1; done

WHEEL_PLATFORMS := manylinux_2_28_x86_64 win_amd64 macosx_11_0_arm64
EXT_CLI := import bpy, os, sys; s = bpy.utils.system_resource('SCRIPTS'); \
  sys.path.insert(0, os.path.join(s, 'addons_core', 'bl_pkg', 'cli')); import blender_ext; \
  sys.exit(blender_ext.main(sys.argv[1:] + ['--valid-tags', os.path.join(s, 'modules', '_bpy_internal', 'extensions', 'tags.py')]))

wheels: $(STAMP)
	for p in $(WHEEL_PLATFORMS); do $(VENV)/bin/python -m pip download --quiet --disable-pip-version-check \
	  --no-deps --only-binary=:all: --python-version=3.11 --platform=$$p -d wheels openexr==3.5.3 || exit 1; done

dist: wheels
	mkdir -p dist
	$(VENV)/bin/python -c "$(EXT_CLI)" build --source-dir . --output-dir dist --split-platforms
