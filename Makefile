# The two commands of the README. Each sets itself up: uv (if missing), then the locked
# virtual environment (.venv, from uv.lock), then Aravis for the GenICam camera driver (Debian
# packages + PyGObject in the venv; skipped with the reason where it cannot be installed), then the job.
UV_VERSION := 0.13.13
UV := $(shell command -v uv 2>/dev/null)

.PHONY: demo test test-fast setup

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
