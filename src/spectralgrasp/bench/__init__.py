"""Benchmarks: `spectralgrasp bench [--only NAME] [--json out.json]`.

Each benchmark is a function registered with `@benchmark("name")` that returns a dict with at
least `median_s`, `min_s`, `max_s`, `runs` and the size of the work; `timed()` builds those.
The modules that define benchmarks are imported when the registry is first asked for its names
(they import torch, MuJoCo and the rest; `spectralgrasp --help` should not pay for that).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from spectralgrasp.errors import FieldError
from spectralgrasp.provenance import git_state, machine_info, timed

__all__ = ["OPTIONS", "BenchOptions", "available", "benchmark", "git_state", "machine_info", "run_benchmarks", "timed"]

_REGISTRY: dict[str, Callable[[], dict[str, Any]]] = {}


@dataclass
class BenchOptions:
    """What a run of the benchmarks was asked for (`spectralgrasp bench --model DIR`), read by them."""

    model_dir: Path | None = None  # the perception benchmarks' classifier; None: the shipped default model


OPTIONS = BenchOptions()


def benchmark(name: str):
    def deco(fn: Callable[[], dict[str, Any]]):
        _REGISTRY[name] = fn
        return fn

    return deco


def available() -> list[str]:
    """The names of every benchmark (importing the modules that register them)."""
    from spectralgrasp.bench import cell, cluster, motion, perception, reconstruction, scene, scenes  # noqa: F401

    return sorted(_REGISTRY)


def run_benchmarks(only: list[str] | None = None, model_dir: Path | None = None) -> dict[str, Any]:
    OPTIONS.model_dir = model_dir
    names = available()
    if only:
        unknown = [n for n in only if n not in names]
        if unknown:
            raise FieldError("bench", "--only", f"unknown benchmark(s) {unknown}", f"choose from {names}")
        names = [n for n in names if n in only]
    out: dict[str, Any] = {"machine": machine_info()}
    for n in names:
        out[n] = _REGISTRY[n]()
    return out
