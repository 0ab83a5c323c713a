# The two commands of the README. Each sets itself up: uv (if missing), then the locked
# virtual environment (.venv, from uv.lock), then Aravis for the GenICam camera driver (Debian
# packages + PyGObject in the venv; skipped with the reason where it cannot be installed), then the job.
UV_VERSION := 0.13.13
UV := $(shell command -v uv 2>/dev/null)

.PHONY: demo test test-fast lint setup mutants mutants-check mutation-report

setup:
ifeq ($(UV),)
	python3 -m pip install --quiet "uv==$(UV_VERSION)"
endif
	uv sync --frozen --quiet
	bash .ci/setup-aravis.sh

demo: setup
	uv run --frozen spectralgrasp demo

test: setup
	uv run --frozen pytest -q

test-fast: setup
	uv run --frozen pytest -q -m "not slow"

# The house rules (docs/developing.md): lint and format (ruff), types (mypy), and the layers of the
# data flow with no import cycles (import-linter; contracts in pyproject.toml). CI runs it first.
lint: setup
	uv run --frozen ruff check src tools studies
	uv run --frozen ruff format --check src tools studies
	uv run --frozen lint-imports
	uv run --frozen mypy

# Mutation testing (docs/mutation.md), not part of `make test`: `make mutants` runs every module in
# pyproject's [tool.mutmut] only_mutate, `make mutants MODULE=cube/scanfile.py` one of them.
# Writes out/mutation/report.md and report.json.
# `make mutants MODULE=... SURVIVORS=1` re-tests only the last run's survivors (after adding tests).
# `make mutants MODULE=world/scenes.py SAMPLE=300` tests a seeded random sample of 300 mutants (SEED=0).
MODULE ?=
SURVIVORS ?=
SAMPLE ?=
SEED ?= 0
mutants: setup
	uv run --frozen python tools/mutation.py run $(if $(SURVIVORS),--survivors) $(if $(SAMPLE),--sample $(SAMPLE) --seed $(SEED)) $(MODULE)

# The check that fits in about 30 minutes on this 2-core machine (docs/mutation.md): the five
# smaller modules whole, the scene generator (2026 mutants, ~1 h whole here) on a seeded sample.
mutants-check: setup
	uv run --frozen python tools/mutation.py run cube/scanfile.py cube/cubefile.py cube/radiometry.py cube/reconstruct.py cli/main.py
	uv run --frozen python tools/mutation.py run world/scenes.py --sample 300 --seed 0

mutation-report: setup
	uv run --frozen python tools/mutation.py report
