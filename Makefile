# The two README commands.  Each bootstraps its own pinned virtual environment.
#   make demo   render the embedded default scene, write images and a report to out/demo
#   make test   run the test suite (what .ci/run calls)
PYTHON ?= python3.11
VENV   := .venv
STAMP  := $(VENV)/.requirements-installed

.PHONY: demo test bench venv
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
