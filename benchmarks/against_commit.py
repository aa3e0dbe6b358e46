"""Wall time of two ``pdrbf`` commands on this working tree against another commit.

In one run of this script, on one machine: ``pdrbf reproduce`` (the paper's tables, with the
sensitivity study and round-off ensembles) and ``pdrbf sweep montecarlo
experiments/paper/step.toml --count COUNT --perturb 0.2 --seed 1``, each on the working tree
(uncommitted edits included) and on ``--baseline`` (a detached ``git worktree`` in a
temporary folder, its C++ extension built by ``pip wheel`` and put in place there; removed
at the end, on error too). Each tree runs ``python -m pdrbf_pin.cli`` with its own root as
``PYTHONPATH`` and working directory, so it imports its own ``pdrbf_pin`` (checked before
anything is timed). One untimed warm-up of each command per tree fills numba's caches (the
whole reproduce, or with ``--short-warmup`` reproduce without its sensitivity study; a
20-plant sweep), then ``--repeat`` timed runs of each command alternate the trees; a timed
run during which numba wrote to the tree's cache (it compiled) lists the files. Every run
writes to a fresh folder. Figures: wall and CPU seconds (the command's processes, workers
included), the 1-minute load average before each run (other work on the machine), and the
speed-ups baseline / current of the best and of the median wall times; a non-zero exit is an
error, not a timing. The working tree's HEAD and package files are compared before and
after: edits made meanwhile are listed. Outputs of the last timed runs are compared:
``report.md``'s table rows (and ``reproduction.json``'s values, output folders aside), the
sweep's ``summary.md``, ``summary.json`` and ``samples.csv`` (largest relative difference of
the numbers). Last stdout line: a JSON object; exit 1 when a command failed.

    python benchmarks/against_commit.py [--baseline 1bb7d61] [--repeat 1] [--count 1000]
"""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
SWEEP_FILE = "experiments/paper/step.toml"
SHOWN_DIFFS = 8  # differing lines (or values) printed per comparison
TAIL = 2000  # characters of a failed command's stderr kept
EXTENSION = "pdrbf_pin/_native"  # the compiled extension's path in a wheel, less its suffix
IMPORT_CHECK = """
import json, pdrbf_pin, pdrbf_pin.cli
info = {"package": pdrbf_pin.__file__}
try:
    from pdrbf_pin import _native
    info["extension"] = _native.__file__
except Exception as exc:
    info["extension"] = f"not importable: {exc}"
try:
    from pdrbf_pin.plant import native_status
    info["native_status"] = native_status()
except Exception as exc:
    info["native_status"] = f"unknown: {exc}"
print(json.dumps(info))
"""


@dataclass
class Tree:
    name: str  # "baseline" or "current"
    root: Path
    commit: str

    def environment(self) -> dict[str, str]:
        return {**os.environ, "PYTHONPATH": str(self.root)}


@dataclass
class Outcome:
    wall_s: float
    cpu_s: float
    returncode: int
    stdout: str
    stderr: str


def git(*args: str, cwd: Path = REPO) -> str:
    done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True)
    return done.stdout.strip()


def execute(tree: Tree, command: list[str]) -> Outcome:
    """Run ``command`` in ``tree`` (its root as cwd and PYTHONPATH), timed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        command, cwd=tree.root, env=tree.environment(), capture_output=True, text=True
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Outcome(wall, cpu, done.returncode, done.stdout, done.stderr)


def cli(tree: Tree, args: list[str]) -> Outcome:
    return execute(tree, [PYTHON, "-m", "pdrbf_pin.cli", *args])


def check_import(tree: Tree) -> dict[str, Any]:
    """Where ``tree``'s interpreter finds ``pdrbf_pin``; raise unless inside ``tree.root``."""
    outcome = execute(tree, [PYTHON, "-c", IMPORT_CHECK])
    if outcome.returncode != 0:
        raise RuntimeError(f"{tree.name}: cannot import pdrbf_pin.cli:\n{outcome.stderr}")
    info: dict[str, Any] = json.loads(outcome.stdout.strip().splitlines()[-1])
    package = Path(info["package"]).resolve()
    if not package.is_relative_to(tree.root.resolve()):
        raise RuntimeError(f"{tree.name}: pdrbf_pin imported from {package}, not {tree.root}")
    return info


def numba_cache(root: Path) -> dict[str, float]:
    """numba's cache files under ``root``'s package (path → mtime)."""
    found = {}
    for pattern in ("*.nbi", "*.nbc"):
        for path in (root / "pdrbf_pin").rglob(pattern):
            found[str(path.relative_to(root))] = path.stat().st_mtime
    return found


def sources(root: Path) -> dict[str, str]:
    """HEAD and the package's files but caches (path → mtime): to see edits during the run."""
    found = {"HEAD": git("rev-parse", "HEAD", cwd=root)}
    for path in (root / "pdrbf_pin").rglob("*"):
        if path.is_file() and "__pycache__" not in path.parts:
            found[str(path.relative_to(root))] = str(path.stat().st_mtime)
    return found


def extension_stale(root: Path) -> bool:
    """Whether the built extension is older than its source (or missing)."""
    source = root / "pdrbf_pin" / "_native.cpp"
    built = list((root / "pdrbf_pin").glob("_native*.so"))
    if not source.is_file():
        return False
    return not built or max(p.stat().st_mtime for p in built) < source.stat().st_mtime


def commands(count: int, short_warmup: bool) -> dict[str, tuple[list[str], list[str]]]:
    """Per command: its timed arguments and its warm-up's (``--out`` is added per run).

    The short reproduce warm-up skips the sensitivity study, whose variants compile kernels
    of their own (the stacked RBF layout): its timed runs then include that compilation."""
    sweep = ["sweep", "montecarlo", SWEEP_FILE, "--perturb", "0.2", "--seed", "1"]
    reproduce = ["reproduce"]
    return {
        "reproduce": (
            reproduce,
            [*reproduce, "--no-sensitivity", "--roundoff", "2"] if short_warmup else reproduce,
        ),
        "sweep": ([*sweep, "--count", str(count)], [*sweep, "--count", "20"]),
    }


def changed(before: dict[str, float], after: dict[str, float]) -> list[str]:
    """numba cache files written between two :func:`numba_cache` snapshots."""
    return sorted(path for path, mtime in after.items() if before.get(path) != mtime)


# -- comparison of outputs ------------------------------------------------------------------


def relative(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b))


def number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def compare_lines(baseline: list[str], current: list[str]) -> dict[str, Any]:
    """Differing lines (a changed line counts once per side) and the first unified diffs."""
    diff = [
        line
        for line in difflib.unified_diff(baseline, current, "baseline", "current", n=0)
        if line[:1] in "+-" and not line.startswith(("+++", "---"))
    ]
    return {
        "identical": not diff,
        "lines": len(baseline),
        "differing_lines": len(diff),
        "first_diffs": diff[:SHOWN_DIFFS],
    }


def compare_report(baseline: Path, current: Path) -> dict[str, Any]:
    texts = [(folder / "report.md").read_text().splitlines() for folder in (baseline, current)]
    tables = [[line for line in text if line.startswith("|")] for text in texts]
    result = {"tables": compare_lines(*tables), "whole_report": compare_lines(*texts)}
    del result["whole_report"]["first_diffs"]
    result["reproduction_json"] = compare_json(
        baseline / "reproduction.json", current / "reproduction.json"
    )
    return result


def json_leaves(value: Any, path: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        leaves: dict[str, Any] = {}
        for key, item in value.items():
            leaves.update(json_leaves(item, f"{path}.{key}" if path else str(key)))
        return leaves
    if isinstance(value, list):
        leaves = {}
        for index, item in enumerate(value):
            leaves.update(json_leaves(item, f"{path}[{index}]"))
        return leaves
    return {path: value}


def compare_values(pairs: dict[str, tuple[Any, Any]]) -> dict[str, Any]:
    """Largest relative difference of the numeric pairs; other pairs must be equal."""
    worst, worst_at, unequal = 0.0, None, []
    for key, (a, b) in pairs.items():
        numeric = [
            x if isinstance(x, int | float) and not isinstance(x, bool) else None for x in (a, b)
        ]
        if numeric[0] is not None and numeric[1] is not None:
            difference = relative(float(numeric[0]), float(numeric[1]))
            if difference > worst:
                worst, worst_at = difference, f"{key}: {a!r} vs {b!r}"
        elif a != b:
            unequal.append(f"{key}: {a!r} vs {b!r}")
    return {
        "identical": worst == 0.0 and not unequal,
        "max_relative_difference": worst,
        "at": worst_at,
        "unequal_non_numeric": len(unequal),
        "first_unequal": unequal[:SHOWN_DIFFS],
    }


def compare_json(baseline: Path, current: Path) -> dict[str, Any]:
    """Numbers and strings of two JSON files; each run's output folder reads as ``OUT``."""
    leaves = [
        json_leaves(
            json.loads(path.read_text().replace(json.dumps(str(path.parent))[1:-1], "OUT"))
        )
        for path in (baseline, current)
    ]
    pairs = {key: (leaves[0][key], leaves[1][key]) for key in leaves[0] if key in leaves[1]}
    result = compare_values(pairs)
    only = sorted(set(leaves[0]) ^ set(leaves[1]))
    result["keys_in_one_only"] = len(only)
    result["first_keys_in_one_only"] = only[:SHOWN_DIFFS]
    result["identical"] = result["identical"] and not only
    return result


def compare_csv(baseline: Path, current: Path) -> dict[str, Any]:
    """``samples.csv`` row by row (matched on the ``sample`` column), column by column."""
    tables = []
    for path in (baseline, current):
        with path.open(newline="") as stream:
            tables.append({row["sample"]: row for row in csv.DictReader(stream)})
    columns = [list(next(iter(t.values()), {}).keys()) for t in tables]
    pairs: dict[str, tuple[Any, Any]] = {}
    per_column: dict[str, float] = {}
    for sample in tables[0].keys() & tables[1].keys():
        for column in set(columns[0]) & set(columns[1]):
            cells = tables[0][sample][column], tables[1][sample][column]
            values = [number(cell) for cell in cells]
            if values[0] is not None and values[1] is not None:
                difference = relative(values[0], values[1])
                per_column[column] = max(per_column.get(column, 0.0), difference)
                pairs[f"{column}[{sample}]"] = (values[0], values[1])
            else:
                pairs[f"{column}[{sample}]"] = cells
    result = compare_values(pairs)
    result["rows"] = [len(t) for t in tables]
    result["columns_in_one_only"] = sorted(set(columns[0]) ^ set(columns[1]))
    result["differing_columns"] = {
        column: difference
        for column, difference in sorted(per_column.items(), key=lambda kv: -kv[1])
        if difference > 0.0
    }
    result["identical"] = (
        result["identical"]
        and not result["columns_in_one_only"]
        and tables[0].keys() == tables[1].keys()
    )
    return result


def compare_sweep(baseline: Path, current: Path) -> dict[str, Any]:
    summaries = [
        (folder / "summary.md").read_text().splitlines() for folder in (baseline, current)
    ]
    return {
        "summary_md": compare_lines(*summaries),
        "summary_json": compare_json(baseline / "summary.json", current / "summary.json"),
        "samples_csv": compare_csv(baseline / "samples.csv", current / "samples.csv"),
    }


# -- the run --------------------------------------------------------------------------------


def make_baseline(revision: str, scratch: Path) -> Tree:
    """A detached worktree of ``revision`` in ``scratch`` (its extension not built yet)."""
    root = scratch / "baseline"
    commit = git("rev-parse", "--verify", f"{revision}^{{commit}}")
    git("worktree", "add", "--detach", str(root), commit)
    return Tree("baseline", root, commit)


def build_extension(tree: Tree, scratch: Path) -> None:
    """Build the tree's wheel with pip, in an isolated environment of the tree's own
    ``[build-system] requires`` (pybind11 is not among .venv's packages), and put its
    extension into the tree's ``pdrbf_pin/``, where ``build_ext --inplace`` would."""
    print(f"{tree.name} {tree.commit[:10]}: worktree {tree.root}; building the extension")
    wheels = scratch / f"{tree.name}-wheel"
    build = subprocess.run(
        [PYTHON, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(wheels), "."],
        cwd=tree.root,
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        raise RuntimeError(f"{tree.name} extension build failed:\n{build.stderr[-TAIL:]}")
    (wheel,) = wheels.glob("*.whl")
    with zipfile.ZipFile(wheel) as archive:
        built = [
            name
            for name in archive.namelist()
            if name.startswith(EXTENSION) and name.endswith(tuple(EXTENSION_SUFFIXES))
        ]
        if not built:
            raise RuntimeError(f"{tree.name}: {wheel.name} holds no {EXTENSION}*")
        for name in built:
            (tree.root / name).write_bytes(archive.read(name))


def fail(tree: Tree, label: str, outcome: Outcome) -> dict[str, Any]:
    last = outcome.stderr.strip().splitlines()[-1:] or ["(no stderr)"]
    print(f"  {label} on {tree.name}: exit {outcome.returncode}: {last[0]}")
    return {
        "tree": tree.name,
        "run": label,
        "returncode": outcome.returncode,
        "wall_s": outcome.wall_s,
        "stderr_tail": outcome.stderr[-TAIL:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="1bb7d61", help="revision to compare against")
    parser.add_argument("--repeat", type=int, default=1, help="timed runs per command and tree")
    parser.add_argument("--count", type=int, default=1000, help="plants of the sweep")
    parser.add_argument("--skip-reproduce", action="store_true", help="time only the sweep")
    parser.add_argument(
        "--short-warmup",
        action="store_true",
        help="warm reproduce up without its sensitivity study (faster, compiles less)",
    )
    args = parser.parse_args()
    if args.repeat < 1 or args.count < 1:
        parser.error("--repeat and --count must be at least 1")

    head = git("rev-parse", "HEAD")
    start_sources = sources(REPO)
    dirty = [line for line in git("status", "--porcelain").splitlines() if line.strip()]
    current = Tree("current", REPO, head)
    wanted = commands(args.count, args.short_warmup)
    if args.skip_reproduce:
        del wanted["reproduce"]
    report: dict[str, Any] = {
        "python": PYTHON,
        "cpus": os.cpu_count(),
        "repeat": args.repeat,
        "count": args.count,
        "current": {"commit": head, "uncommitted_paths": len(dirty)},
        "errors": [],
    }
    errors: list[dict[str, Any]] = report["errors"]
    scratch = Path(tempfile.mkdtemp(prefix="pdrbf-against-"))
    baseline: Tree | None = None
    try:
        baseline = make_baseline(args.baseline, scratch)
        build_extension(baseline, scratch)
        report["baseline"] = {"revision": args.baseline, "commit": baseline.commit}
        trees = [baseline, current]
        for tree in trees:
            info = check_import(tree)
            info["extension_older_than_source"] = extension_stale(tree.root)
            report[tree.name].update(info)
            print(f"{tree.name} ({tree.commit[:10]}): {json.dumps(info)}")
        if dirty:
            print(f"current tree: {len(dirty)} uncommitted paths (timed as they are)")

        runs = 0

        def out_dir(tree: Tree, label: str) -> Path:
            nonlocal runs
            runs += 1
            return scratch / "out" / f"{runs:02d}-{tree.name}-{label}"  # does not exist yet

        for name, (_, warm_args) in wanted.items():
            for tree in trees:
                outcome = cli(tree, [*warm_args, "--out", str(out_dir(tree, name + "-warmup"))])
                print(f"  warm-up {name} on {tree.name}: {outcome.wall_s:.1f} s")
                if outcome.returncode != 0:
                    errors.append(fail(tree, f"{name} warm-up", outcome))

        figures: dict[str, Any] = {}
        last_out: dict[tuple[str, str], Path] = {}
        for name in wanted:
            figures[name] = {
                "args": wanted[name][0],
                **{
                    t.name: {"wall_s": [], "cpu_s": [], "load_1min": [], "compiled": []}
                    for t in trees
                },
            }
        for index in range(args.repeat):
            order = trees if index % 2 == 0 else trees[::-1]
            for name, (timed_args, _) in wanted.items():
                for tree in order:
                    folder = out_dir(tree, name)
                    cache, load = numba_cache(tree.root), os.getloadavg()[0]
                    outcome = cli(tree, [*timed_args, "--out", str(folder)])
                    compiled = changed(cache, numba_cache(tree.root))
                    if outcome.returncode != 0:
                        errors.append(fail(tree, f"{name} run {index + 1}", outcome))
                        continue
                    entry = figures[name][tree.name]
                    entry["wall_s"].append(outcome.wall_s)
                    entry["cpu_s"].append(outcome.cpu_s)
                    entry["load_1min"].append(load)
                    entry["compiled"].append(compiled)
                    last_out[(name, tree.name)] = folder
                    note = f" (numba wrote {len(compiled)} cache files)" if compiled else ""
                    print(
                        f"  {name} run {index + 1} on {tree.name}: {outcome.wall_s:.1f} s wall, "
                        f"{outcome.cpu_s:.1f} s CPU, load {load:.1f} before{note}"
                    )

        print()
        for name, entry in figures.items():
            for tree in trees:
                walls = entry[tree.name]["wall_s"]
                entry[tree.name]["best_wall_s"] = min(walls) if walls else None
                entry[tree.name]["median_wall_s"] = statistics.median(walls) if walls else None
            best = [entry[t.name]["best_wall_s"] for t in trees]
            middle = [entry[t.name]["median_wall_s"] for t in trees]
            entry["speedup"] = best[0] / best[1] if None not in best else None
            # The medians' ratio beside the best's: on a shared machine one quick or slow
            # run moves the best, and the two disagreeing says the difference is noise.
            entry["median_speedup"] = middle[0] / middle[1] if None not in middle else None
            shown = " vs ".join(
                f"{t.name} {b:.1f} s" if b is not None else f"{t.name} failed"
                for t, b in zip(trees, best, strict=True)
            )
            ratio = (
                f"; speed-up baseline/current {entry['speedup']:.2f}× (best), "
                f"{entry['median_speedup']:.2f}× (median)"
                if entry["speedup"] and entry["median_speedup"]
                else ""
            )
            print(f"{name}: {shown}{ratio}")
            folders = last_out.get((name, "baseline")), last_out.get((name, "current"))
            if folders[0] is None or folders[1] is None:
                entry["outputs"] = None
                continue
            try:
                compare = compare_report if name == "reproduce" else compare_sweep
                entry["outputs"] = compare(folders[0], folders[1])
            except (OSError, ValueError, KeyError) as exc:
                entry["outputs"] = {"error": f"{type(exc).__name__}: {exc}"}
            print(f"  outputs: {json.dumps(entry['outputs'], ensure_ascii=False)}")
        report["commands"] = figures
        end_sources = sources(REPO)
        edited = sorted(
            key
            for key in start_sources.keys() | end_sources.keys()
            if start_sources.get(key) != end_sources.get(key)
        )
        report["current"]["changed_during_run"] = edited
        if edited:
            print(
                f"note: the current tree changed during the run ({len(edited)} paths: "
                f"{', '.join(edited[:SHOWN_DIFFS])}); its figures mix versions"
            )
    except Exception as exc:
        errors.append({"error": f"{type(exc).__name__}: {exc}"})
        print(f"error: {exc}", file=sys.stderr)
    finally:
        if baseline is not None:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(baseline.root)],
                cwd=REPO,
                check=False,
            )
        shutil.rmtree(scratch, ignore_errors=True)
    print(json.dumps(report, ensure_ascii=False))
    sys.exit(1 if errors else 0)


if __name__ == "__main__":
    main()
