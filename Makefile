# Two entry points, each of which sets everything up on a fresh machine:
#   make reproduce   -> the paper's two cases: figures, report, accuracy table (results/)
#   make test        -> the test suite (what CI runs through .ci/run)
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
OUT    ?= results

.PHONY: reproduce test setup clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $@

setup: $(VENV)/.installed

reproduce: $(VENV)/.installed
	$(VENV)/bin/crank-slider reproduce --force --out $(OUT)

test: $(VENV)/.installed
	@if [ -f tools/install-chromium.sh ]; then bash tools/install-chromium.sh; fi
	$(VENV)/bin/ruff check crank_slider observer tests
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) $(OUT)
