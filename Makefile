# A fresh start in two commands (README, "Quick start"):
#   make demo    one episode: python -m sandsim +task=letter planner=ours
#   make test    the test suite: python -m pytest -n 2  (extra pytest arguments: make test PYTEST_ARGS='-m "not slow"')
# and the documentation site (docs/, mkdocs.yml; CI runs it after make test):
#   make docs    python -m mkdocs build --strict into site/: any warning (a broken link or anchor, a page
#                missing from the nav, a docstring griffe cannot read) fails it
# All three first create the project's environment, .venv (Python 3.11), when it is missing or older than
# pyproject.toml or constraints.txt, and install into it exactly the versions pinned in constraints.txt.
# `make lock` pins them again after a change of the dependencies in pyproject.toml.

PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: demo test docs env lock

demo: $(STAMP)
	$(VENV)/bin/python -m sandsim +task=letter planner=ours

test: $(STAMP)
	$(VENV)/bin/python -m pytest -n 2 $(PYTEST_ARGS)

# NO_MKDOCS_2_WARNING: Material for MkDocs prints a banner about its end of life on every build
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/python -m mkdocs build --strict --site-dir site

env: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet -c constraints.txt pip
	$(VENV)/bin/python -m pip install -c constraints.txt --build-constraint constraints.txt -e ".[dev]"
	touch $@

# fresh resolves by pip (no package is installed) of ".[dev]" and of the build requirements of
# pyproject.toml (setuptools, wheel), written as pins into constraints.txt
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --dry-run --quiet --ignore-installed --report .lock-venv/report.json -e ".[dev]"
	.lock-venv/bin/python -m pip install --dry-run --quiet --ignore-installed --report .lock-venv/build.json \
	    $$(.lock-venv/bin/python -c 'import tomllib; print(" ".join(r.replace(" ", "") for r in tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"]))')
	.lock-venv/bin/python .ci/write-lock constraints.txt .lock-venv/report.json .lock-venv/build.json
	rm -rf .lock-venv
