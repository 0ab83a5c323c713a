"""Mutation testing of the imager's Python layer with mutmut, and its report.

    uv run --frozen python tools/mutation.py run [MODULE ...]   # e.g. cube/scanfile.py; none: all
    uv run --frozen python tools/mutation.py report             # report of what mutants/ holds
    uv run --frozen python tools/mutation.py run world/scenes.py --sample 300 --seed 0   # a random sample

`run` hands mutmut (configured in pyproject.toml, [tool.mutmut]) the mutant names of the chosen
modules, so only their mutants are (re)tested, then writes the report. Each mutant runs only the
tests that call the mutated function (mutmut's own map), stopping at the first failure.

The report (out/mutation/report.md and report.json) counts, per module: killed (a test failed),
survived, timeout, no tests (no selected test calls the function), and, among the survivors, those
triaged by hand in tools/mutation_triage.json as "equivalent" (no observable change) or "out of
scope" (the behaviour is not this package's promise, or not worth a test); every other survivor
is listed with its diff. A triage entry is keyed by the function and the mutated line, not by
mutmut's mutant number, which shifts whenever the function is edited.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRIAGE = ROOT / "tools" / "mutation_triage.json"
OUT = ROOT / "out" / "mutation"
MUTANTS = ROOT / "mutants"

# mutmut's exit-code convention (mutmut.stats.status_by_exit_code), folded into the report's words
_STATUS = {
    1: "killed",
    3: "killed",
    0: "survived",
    5: "no tests",
    33: "no tests",
    34: "skipped",
    36: "timeout",
    -24: "timeout",
    24: "timeout",
    152: "timeout",
    255: "timeout",
    37: "killed",
    None: "not checked",
    -11: "segfault",
    -9: "segfault",
}  # a crash (e.g. bad indices reaching the numba kernel)


def _modules() -> list[str]:
    """The mutated modules, as paths under src/spectralgrasp (from pyproject's only_mutate)."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]
    return [p.removeprefix("src/spectralgrasp/") for p in cfg["only_mutate"]]


def _dotted(module: str) -> str:
    m = module.removeprefix("src/").removeprefix("spectralgrasp/").removesuffix(".py")
    return "spectralgrasp." + m.replace("/", ".").removeprefix("spectralgrasp.")


def _resolve(names: list[str]) -> list[str]:
    known = _modules()
    out = []
    for n in names:
        rel = n.removeprefix("src/").removeprefix("spectralgrasp/")
        if not rel.endswith(".py"):
            rel = rel.replace(".", "/") + ".py"
        if rel not in known:
            sys.exit(
                f"module {n!r} is not configured for mutation; pyproject [tool.mutmut] only_mutate has: "
                + ", ".join(known)
            )
        out.append(rel)
    return out


def _survivors(modules: list[str]) -> list[str]:
    names = []
    for m in modules:
        meta = MUTANTS / "src" / "spectralgrasp" / (m + ".meta")
        if meta.exists():
            names += [k for k, v in json.loads(meta.read_text())["exit_code_by_key"].items() if v == 0]
    return names


def _all_mutants(modules: list[str]) -> list[str]:
    names = []
    for m in modules:
        meta = MUTANTS / "src" / "spectralgrasp" / (m + ".meta")
        if not meta.exists():
            sys.exit(
                f"no mutants of {m} generated yet: run `make mutants MODULE={m}` once (or any module: "
                "mutmut generates every module's mutants at the start of a run)"
            )
        names += sorted(json.loads(meta.read_text())["exit_code_by_key"])
    return names


def sample_names(modules: list[str], n: int, seed: int) -> list[str]:
    """A reproducible random sample of n mutants of the modules (all of them if there are fewer)."""
    import random

    names = _all_mutants(modules)
    return sorted(random.Random(seed).sample(names, min(n, len(names))))


STATS = MUTANTS / "mutmut-stats.json"
STATS_SOURCES = MUTANTS / "stats-sources.json"


def _fresh_stats_if_sources_changed() -> None:
    """mutmut 3.10 keeps its test -> function map across runs and re-records it only for test files
    that changed. A function added or renamed in the source since (e.g. by a merge) is then mapped
    to those test files alone, so its mutants run too few tests and survive falsely (seen: a new
    scanfile._read_scan mapped to 5 CLI tests, not the 40 that read scans). So whenever a mutated
    module's source differs from the one the map was recorded on, drop the map: mutmut records it
    afresh from every selected test (a few minutes)."""
    import hashlib

    now = {m: hashlib.sha256((ROOT / "src" / "spectralgrasp" / m).read_bytes()).hexdigest() for m in _modules()}
    before = json.loads(STATS_SOURCES.read_text()) if STATS_SOURCES.exists() else None
    if before != now:
        if STATS.exists():
            print("mutated sources changed since mutmut's test map was recorded: recording it afresh", flush=True)
            STATS.unlink()
        MUTANTS.mkdir(exist_ok=True)
        STATS_SOURCES.write_text(json.dumps(now, indent=1) + "\n")


def run(
    modules: list[str], max_children: int, survivors_only: bool = False, sample: int | None = None, seed: int = 0
) -> int:
    modules = _resolve(modules) if modules else _modules()
    _fresh_stats_if_sources_changed()
    # Named mutants are always re-tested; --survivors re-tests only the last run's survivors (after
    # adding tests: a killed mutant stays killed when tests are only added or made stricter).
    # --sample N tests a seeded random sample of N mutants (for a module too large to run whole in
    # the time at hand; with --survivors, only the sample's survivors).
    if sample is not None:
        names = sample_names(modules, sample, seed)
        if survivors_only:
            surv = set(_survivors(modules))
            names = [n for n in names if n in surv]
    else:
        names = _survivors(modules) if survivors_only else [f"{_dotted(m)}.*" for m in modules]
    if not names:
        print("no survivors to re-test")
        return 0
    cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *names]
    # Each mutant runs in a process forked from mutmut's. Numba's OpenMP threading layer kills a
    # forked child (SIGTERM: "fork() called from a process already using GNU OpenMP"), so use the
    # fork-safe workqueue layer, one thread per worker (the workers already fill the cores).
    env = os.environ | {"NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    print("+", " ".join(cmd[:6]), f"... ({len(names)} mutant names or globs)", flush=True)
    t0 = datetime.now(timezone.utc)
    rc = subprocess.call(cmd, cwd=ROOT, env=env)
    elapsed = (datetime.now(timezone.utc) - t0).total_seconds()
    info = {
        "modules": modules,
        "survivors_only": survivors_only,
        "started_utc": t0.isoformat(timespec="seconds"),
        "elapsed_s": round(elapsed, 1),
        "max_children": max_children,
        "mutmut_exit_code": rc,
        "load_avg_1_5_15": [round(x, 2) for x in os.getloadavg()],
    }
    if sample is not None:
        info |= {"sample": sample, "sample_seed": seed, "mutants_tested": len(names)}
    report(run_info=info, sample=sample_names(modules, sample, seed) if sample is not None else None)
    return rc


def _triage() -> dict:
    return json.loads(TRIAGE.read_text()) if TRIAGE.exists() else {}


def _mutated_line(diff: str) -> str:
    plus = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    minus = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    return " | ".join(plus) if plus else "(removed) " + " | ".join(minus)


def _function(mutant: str) -> str:
    """`spectralgrasp.cube.scanfile.xǁRawScanǁvalidate__mutmut_3` -> `RawScan.validate`."""
    name = mutant.partition("__mutmut_")[0].rpartition(".")[2]
    if name.startswith("xǁ"):
        cls, _, meth = name[2:].partition("ǁ")
        return f"{cls}.{meth}"
    return name.removeprefix("x_")


def report(run_info: dict | None = None, sample: list[str] | None = None) -> dict:
    """Write the report. With `sample` (mutant names), also count the sample's mutants alone."""
    os.chdir(ROOT)
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    triage = _triage()
    per_module: dict[str, Counter] = {}
    survivors: list[dict] = []
    used_triage: set[str] = set()
    for module in _modules():
        path = Path("src/spectralgrasp") / module
        meta = MUTANTS / (str(path) + ".meta")
        counts: Counter = Counter()
        if meta.exists():
            for name, code in json.loads(meta.read_text())["exit_code_by_key"].items():
                status = _STATUS.get(code, "suspicious")
                if status == "survived":
                    diff = get_diff_for_mutant(name, path=path)
                    key = f"{_function(name)}: {_mutated_line(diff)}"
                    verdict = triage.get(key)
                    if verdict:
                        used_triage.add(key)
                        status = verdict["verdict"]
                    survivors.append(
                        {
                            "module": module,
                            "mutant": name,
                            "key": key,
                            "status": status,
                            "reason": verdict["reason"] if verdict else None,
                            "diff": diff,
                        }
                    )
                counts[status] += 1
        per_module[module] = counts
    columns = ["killed", "survived", "equivalent", "out of scope", "timeout", "segfault", "no tests", "not checked"]
    doc = {
        "generated_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "run": run_info,
        "counts": {
            m: {c: per_module[m].get(c, 0) for c in columns} | {"total": sum(per_module[m].values())}
            for m in per_module
        },
        "survivors": survivors,
        "stale_triage_entries": sorted(set(triage) - used_triage),
    }
    if sample is not None:
        doc["sample_counts"] = _sample_counts(sample, survivors, columns)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "report.json").write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    lines = [
        "# Mutation report",
        "",
        f"Generated {doc['generated_utc']}" + (f"; run: {json.dumps(run_info)}" if run_info else ""),
        "",
        "| module | " + " | ".join(columns) + " | total |",
        "|---" * (len(columns) + 2) + "|",
    ]
    for m, c in doc["counts"].items():
        lines.append(f"| {m} | " + " | ".join(str(c[k]) for k in columns) + f" | {c['total']} |")
    if sample is not None:
        lines += [
            "",
            f"Sample of {len(sample)} mutants (seed {run_info.get('sample_seed') if run_info else '?'}), "
            "counted alone:",
            "",
            "| module | " + " | ".join(columns) + " | total |",
            "|---" * (len(columns) + 2) + "|",
        ]
        for m, c in doc["sample_counts"].items():
            lines.append(f"| {m} | " + " | ".join(str(c[k]) for k in columns) + f" | {c['total']} |")
    open_ = [s for s in survivors if s["status"] == "survived"]
    lines += ["", f"## Survivors not triaged ({len(open_)})", ""]
    for s in open_:
        lines += [f"### {s['mutant']}", "", "```diff", s["diff"], "```", ""]
    done = [s for s in survivors if s["status"] != "survived"]
    lines += [f"## Triaged survivors ({len(done)})", ""]
    lines += [f"- {s['status']}: `{s['key']}` ({s['mutant']}): {s['reason']}" for s in done]
    (OUT / "report.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT / 'report.md'} and {OUT / 'report.json'}")
    for m, c in doc["counts"].items():
        print(f"  {m}: " + ", ".join(f"{k} {v}" for k, v in c.items() if v))
    return doc


def _sample_counts(sample: list[str], survivors: list[dict], columns: list[str]) -> dict:
    status_of = {s["mutant"]: s["status"] for s in survivors}
    out: dict[str, Counter] = {}
    for module in _modules():
        meta = MUTANTS / "src" / "spectralgrasp" / (module + ".meta")
        if not meta.exists():
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        for name in sample:
            if name in codes:
                st = status_of.get(name) or _STATUS.get(codes[name], "suspicious")
                out.setdefault(module, Counter())[st] += 1
    return {m: {c: v.get(c, 0) for c in columns} | {"total": sum(v.values())} for m, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run mutmut on the given modules (default: all configured), then report")
    r.add_argument("modules", nargs="*", help="e.g. cube/scanfile.py or spectralgrasp.cube.scanfile")
    r.add_argument("--max-children", type=int, default=os.cpu_count() or 2)
    r.add_argument("--survivors", action="store_true", help="re-test only the survivors of the last run")
    r.add_argument("--sample", type=int, default=None, help="test a seeded random sample of this many mutants")
    r.add_argument("--seed", type=int, default=0, help="seed of --sample")
    rep = sub.add_parser("report", help="write out/mutation/report.{md,json} from mutants/")
    rep.add_argument("modules", nargs="*", help="with --sample: the modules the sample was drawn from")
    rep.add_argument("--sample", type=int, default=None, help="also count this sample (same --seed as the run)")
    rep.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.cmd == "run":
        return run(a.modules, a.max_children, a.survivors, a.sample, a.seed)
    mods = _resolve(a.modules) if a.modules else _modules()
    report(
        run_info={"sample_seed": a.seed} if a.sample is not None else None,
        sample=sample_names(mods, a.sample, a.seed) if a.sample is not None else None,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
