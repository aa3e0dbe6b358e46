"""The baseline study of docs/paper-notes.md §10: tuned-vs-tuned, then Monte Carlo.

For each test of this folder (the paper's four, the UR5 and Panda payload tests) and each of
its six controllers (PD+G, PD+G+RBFNN, PID+G, adaptive gravity, Slotine–Li, computed torque):

1. **tune**: ``pdrbf_pin.tuning.tune`` — what ``pdrbf tune FILE --controller C --params P
   --budget B --seed S [--robust N]`` runs — on the test's own plant (or the mean over N
   perturbed plants), objective ITAE, the same budget for every controller, parameters
   :data:`PARAMS` searched within ×/÷5 of the file's values;
2. **nominal**: one run on the test's plant with the file's values and with the tuned ones
   (ITAE, effort ∫Σ τ² dt);
3. **mc**: the tuned controllers on ``count`` plants, every inertial parameter, link length
   and damping within ±``perturb`` — the sampler and seeds of ``pdrbf sweep montecarlo``
   (sample i from child i of ``SeedSequence(seed)``), so plant i is the same plant for every
   controller and the same as the CLI's sweep with that seed; ITAE and effort per plant;
4. **table**: median and 95th-percentile ITAE over all plants (a diverged run counts as
   +∞), the share of plants where each controller's ITAE is below the tuned PD+G's on the
   same plant (a diverged run beats nothing; every run beats a diverged PD+G), the median
   effort of the runs that did not diverge, the divergences — ``OUT/table.md``.

Every stage writes its results under ``OUT/TEST/`` and skips what is already there (rerun to
resume; delete a file to redo it)::

    python experiments/baselines/study.py --count 1000 --budget 240 --seed 1
    python experiments/baselines/study.py --tests step,uncertainty --stage tune   # a part
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
TESTS = ("step", "sinusoid", "disturbance", "uncertainty", "ur5_payload", "panda_payload")
CONTROLLERS = ("pdg", "pdg_rbfnn", "pidg", "adaptive_gravity", "slotine_li", "ctc")
#: What ``pdrbf tune --params`` searches for each controller.
PARAMS = {
    "pdg": ("kp", "kd"),
    "pdg_rbfnn": ("kp", "kd", "alpha"),
    "pidg": ("kp", "kd", "ki"),
    "adaptive_gravity": ("kp", "kd", "rate"),
    "slotine_li": ("kd", "lam", "rate"),
    "ctc": ("kp", "kd"),
}
LABELS = {
    "pdg": "PD+G",
    "pdg_rbfnn": "PD+G+RBFNN",
    "pidg": "PID+G",
    "adaptive_gravity": "adaptive gravity",
    "slotine_li": "Slotine–Li",
    "ctc": "computed torque",
}
BATCH = 64


def _say(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    temporary.replace(path)


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def _setup(test: str) -> Any:
    from pdrbf_pin.experiments import Experiment

    return Experiment.load(HERE / f"{test}.toml").build()


def tune_stage(
    test: str,
    controllers: Sequence[str],
    budget: int,
    seed: int,
    jobs: int,
    out: Path,
    robust: int = 0,
) -> None:
    """Tune each controller (resumable: ``OUT/TEST/tuning.json``); with ``robust = N`` each
    candidate is scored by its mean ITAE over N plants perturbed by ±20 % (``--robust N``)."""
    from pdrbf_pin.executors import make_executor
    from pdrbf_pin.tuning import tune

    path = out / test / "tuning.json"
    done = _read_json(path)
    setup = _setup(test)
    for name in controllers:
        entry = done.get(name, {})
        if (entry.get("budget"), entry.get("seed"), entry.get("robust", 0)) == (
            budget,
            seed,
            robust,
        ):
            continue
        started = time.perf_counter()
        with make_executor(jobs) as executor:
            result = tune(
                setup,
                controller=name,
                params=PARAMS[name],
                budget=budget,
                seed=seed,
                robust=robust,
                executor=executor,
            )
        done[name] = {
            **result.to_dict(),
            "params": list(PARAMS[name]),
            "budget": budget,
            "seed": seed,
            "robust": robust,
            "overrides": result.overrides(),
            "seconds": time.perf_counter() - started,
        }
        _write_json(path, done)
        _say(
            f"{test} {name}: ITAE {result.initial_score:.4g} -> {result.best_score:.4g} "
            f"({result.evaluations} runs, {done[name]['seconds']:.0f} s)"
        )


def _tuned(test: str, out: Path) -> dict[str, list[str]]:
    tuning = _read_json(out / test / "tuning.json")
    return {name: entry["overrides"] for name, entry in tuning.items()}


def nominal_stage(test: str, controllers: Sequence[str], out: Path) -> None:
    """One run per controller on the test's plant, file values and tuned values, each with
    its round-off ensemble (is the single run's ITAE reproducible?)."""
    from pdrbf_pin.experiments import run_controller
    from pdrbf_pin.roundoff import roundoff_ensemble

    setup = _setup(test)
    tuned = _tuned(test, out)
    rows: dict[str, Any] = {}
    for name in controllers:
        entry: dict[str, Any] = {}
        variants = [("file", setup)]
        if name in tuned:
            variants.append(("tuned", setup.with_overrides(tuned[name])))
        for label, variant in variants:
            run = run_controller(variant, name)
            ensemble = roundoff_ensemble(variant, name)
            spread = ensemble.index("itae")
            entry[label] = {
                "itae": run.metrics.index("itae"),
                "effort": None if run.result.diverged else run.metrics.aggregate.effort,
                "diverged": run.result.diverged,
                "roundoff": {
                    "members": ensemble.size,
                    "diverged": ensemble.diverged,
                    "sensitive": ensemble.sensitive,
                    "label": ensemble.label,
                    "itae": spread.to_dict(),
                    "itae_text": spread.describe() if spread.defined else None,
                },
            }
        rows[name] = entry
    _write_json(out / test / "nominal.json", rows)


def _plants(setup: Any, count: int, fraction: float, seed: int, ids: Sequence[int]) -> list[Any]:
    """Plants ``ids`` of ``pdrbf sweep montecarlo --count count --perturb fraction --seed``."""
    from pdrbf_pin.urdf_tools import RandomPerturbation

    sampler = RandomPerturbation(fraction, include_lengths=True)
    original = setup.plant.parameters()
    seeds = np.random.SeedSequence(seed).spawn(count)
    return [
        setup.plant.perturbed(sampler.sample(original, np.random.default_rng(seeds[i])))
        for i in ids
    ]


def mc_stage(
    test: str, controllers: Sequence[str], count: int, fraction: float, seed: int, out: Path
) -> None:
    """The tuned controllers on ``count`` perturbed plants (``OUT/TEST/mc_NAME.csv``)."""
    from pdrbf_pin.experiments import batch_metrics, run_on_plants

    setup = _setup(test)
    tuned = _tuned(test, out)
    for name in controllers:
        path = out / test / f"mc_{name}.csv"
        meta = out / test / f"mc_{name}.json"
        record = {"count": count, "perturb": fraction, "seed": seed, "tuned": tuned.get(name)}
        if path.exists() and _read_json(meta) == record:
            continue
        variant = setup.with_overrides(tuned[name]) if name in tuned else setup
        started = time.perf_counter()
        rows = []
        for first in range(0, count, BATCH):
            ids = list(range(first, min(first + BATCH, count)))
            batch = run_on_plants(variant, name, _plants(setup, count, fraction, seed, ids))
            for sample, metrics in zip(
                ids, batch_metrics(batch, setup.config.aggregation), strict=True
            ):
                rows.append(
                    {
                        "sample": sample,
                        "itae": metrics.index("itae"),
                        "effort": None if metrics.diverged else metrics.aggregate.effort,
                        "diverged": metrics.diverged,
                    }
                )
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        _write_json(meta, {**record, "seconds": time.perf_counter() - started})
        _say(f"{test} {name}: {count} plants in {time.perf_counter() - started:.0f} s")


def _column(path: Path, key: str) -> np.ndarray:
    with path.open(newline="") as stream:
        return np.array(
            [
                float(row[key]) if row[key] not in ("", "None") else math.nan
                for row in csv.DictReader(stream)
            ]
        )


def table_stage(tests: Sequence[str], controllers: Sequence[str], out: Path) -> str:
    """The Markdown table of the study (also written to ``OUT/table.md``)."""
    lines = [
        "| test | controller | ITAE file values | ITAE tuned | MC median ITAE | MC p95 ITAE "
        "| beats PD+G | MC median effort ∫τ² [N²m²s] (runs that did not diverge) | diverged |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for test in tests:
        nominal = _read_json(out / test / "nominal.json")
        base_path = out / test / "mc_pdg.csv"
        base = _column(base_path, "itae") if base_path.exists() else None
        for name in controllers:
            entry = nominal.get(name, {})

            def fmt(value: Any) -> str:
                if value is None:
                    return "–"
                return "∞ (diverged)" if math.isinf(value) else f"{value:.4g}"

            def single(run: dict[str, Any]) -> str:
                """A single run's ITAE, and its median and quantiles over the round-off
                ensemble where it is sensitive to round-off."""
                text = fmt(run.get("itae"))
                roundoff = run.get("roundoff") or {}
                if roundoff.get("sensitive") and roundoff.get("itae_text") is not None:
                    text += f" (sensitive to round-off: {roundoff['itae_text']})"
                elif roundoff.get("sensitive"):
                    text += (
                        f" (sensitive to round-off: {roundoff['diverged']} round-off "
                        "neighbours diverge)"
                    )
                return text

            file_itae = single(entry.get("file", {}))
            tuned_itae = single(entry.get("tuned", {}))
            path = out / test / f"mc_{name}.csv"
            if path.exists():
                itae, effort = _column(path, "itae"), _column(path, "effort")
                # A diverged run ranks last: ITAE +∞ (so the median and p95 are over all runs).
                ranked = np.where(np.isfinite(itae), itae, np.inf)
                median = fmt(float(np.median(ranked)))
                p95 = fmt(float(np.percentile(ranked, 95, method="higher")))
                finite = np.isfinite(effort)
                effort_median = fmt(float(np.median(effort[finite]))) if finite.any() else "–"
                diverged = int(np.sum(~np.isfinite(itae)))
                share = "–"
                if base is not None and name != "pdg" and base.size == itae.size:
                    better = np.isfinite(itae) & (~np.isfinite(base) | (itae < base))
                    share = f"{100 * np.mean(better):.0f} %"
                count = f"{diverged}/{itae.size}"
            else:
                median = p95 = effort_median = share = count = "–"
            lines.append(
                f"| {test} | {LABELS[name]} | {file_itae} | {tuned_itae} | {median} | {p95} "
                f"| {share} | {effort_median} | {count} |"
            )
    text = "\n".join(lines) + "\n"
    (out / "table.md").parent.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text, encoding="utf-8")
    return text


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tests", default=",".join(TESTS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument(
        "--stage", choices=("tune", "nominal", "mc", "table", "all"), default="all"
    )
    parser.add_argument("--count", type=int, default=1000, help="Monte Carlo plants")
    parser.add_argument("--perturb", type=float, default=0.2)
    parser.add_argument("--budget", type=int, default=240, help="tuning runs per controller")
    parser.add_argument("--seed", type=int, default=1, help="Monte Carlo plants' seed")
    parser.add_argument("--tune-seed", type=int, default=None, help="[default: --seed]")
    parser.add_argument("--robust", type=int, default=0, help="tune on the mean of N plants")
    parser.add_argument("--jobs", type=int, default=1, help="processes of the tuning")
    parser.add_argument("--out", default="results/baselines")
    args = parser.parse_args(argv)
    tests = [t for t in args.tests.split(",") if t]
    controllers = [c for c in args.controllers.split(",") if c]
    out = Path(args.out)
    for test in tests:
        if args.stage in ("tune", "all"):
            tune_seed = args.seed if args.tune_seed is None else args.tune_seed
            tune_stage(test, controllers, args.budget, tune_seed, args.jobs, out, args.robust)
        if args.stage in ("nominal", "all"):
            nominal_stage(test, controllers, out)
        if args.stage in ("mc", "all"):
            mc_stage(test, controllers, args.count, args.perturb, args.seed, out)
    print(table_stage(tests, controllers, out))


if __name__ == "__main__":
    main()
