"""docs/paper-notes.md's benchmark tables, rendered from ``pdrbf benchmark`` results.

Reads ``OUT/benchmark.json`` of one results folder (and, with ``--against``, of a second
folder holding the same runs paired against another reference, as ``--resume --reference``
writes it) and prints one Markdown row per test × controller: the median index with its
95 % bootstrap interval, p95, divergences, the paired ratio to the first folder's reference
with its interval (and to the second's), and the spread of the controller's tuning seeds'
best scores, "not converged" above the protocol's threshold. Nothing is typed in: every
number is the results' own, rounded to 3 significant figures.

    python experiments/benchmarks/notes_table.py results/baselines_ur5 \\
        --against results/baselines_ur5_vs_rbfnn --test "baselines_ur5_payload=UR5 payload" \\
        --label "pdg_rbfnn_constant=RBFNN, one constant neuron"
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pdrbf_pin.benchmark import CONVERGENCE_SPREAD
from pdrbf_pin.names import INDEX_LABELS, label


def figure(value: float) -> str:
    """``value`` to 3 significant figures, as the notes print them."""
    return f"{value:.3g}"


def interval(entry: dict[str, float] | None) -> str:
    """``estimate [low, high]``, or ``–`` for none."""
    if entry is None:
        return "–"
    return f"{figure(entry['estimate'])} [{figure(entry['low'])}, {figure(entry['high'])}]"


def pair(text: str) -> tuple[str, str]:
    """``NAME=LABEL`` as (NAME, LABEL)."""
    name, equals, shown = text.partition("=")
    if not (name and equals and shown):
        raise argparse.ArgumentTypeError(f"expected NAME=LABEL, got {text!r}")
    return name, shown


def read(folder: Path) -> dict[str, Any]:
    path = folder / "benchmark.json"
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError) as exc:
        print(
            f"notes_table.py: error: {path}: cannot read a benchmark's results ({exc})",
            file=sys.stderr,
        )
        raise SystemExit(2) from None


def rows(
    results: dict[str, Any],
    against: dict[str, Any] | None,
    names: dict[str, str],
    labels: dict[str, str],
) -> list[str]:
    threshold = results["protocol"].get("convergence_spread", CONVERGENCE_SPREAD)
    lines = []
    for test in results["tests"]:
        for controller in results["controllers"]:
            key = f"{test}/{controller}"
            cell = results["table"][key]
            tuning = results.get("tuning", {}).get(key)
            spread = "–"
            if tuning is not None:
                spread = f"{100 * tuning['spread']:.0f} %"
                if tuning["spread"] > threshold:
                    spread += " (not converged)"
            columns = [
                names.get(test, test),
                label(controller, labels),
                interval(cell["median"]),
                figure(cell["p95"]),
                f"{cell['diverged']} of {cell['plants']}",
                interval(cell.get("ratio")),
            ]
            if against is not None:
                columns.append(interval(against["table"][key].get("ratio")))
            columns.append(spread)
            lines.append("| " + " | ".join(columns) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a pdrbf benchmark results folder")
    parser.add_argument("--against", type=Path, help="the same runs against another reference")
    parser.add_argument(
        "--test", action="append", type=pair, default=[], help="NAME=LABEL: a test's display name"
    )
    parser.add_argument(
        "--label",
        action="append",
        type=pair,
        default=[],
        help="KEY=LABEL: a controller's display name",
    )
    args = parser.parse_args()
    results = read(args.results)
    against = None if args.against is None else read(args.against)
    names = dict(args.test)
    labels = dict(args.label)
    reference = label(results["reference"], labels)
    index = results["protocol"]["index"]
    header = ["test", "controller", f"median {INDEX_LABELS.get(index, index)} [95 % CI]"]
    header += ["p95", "diverged"]
    header.append(f"ratio to {reference} [95 % CI]")
    if against is not None:
        header.append(f"ratio to {label(against['reference'], labels)} [95 % CI]")
    header.append("tuning seeds' spread")
    print("| " + " | ".join(header) + " |")
    print(
        "|" + "|".join("---:" if name in ("p95", "diverged") else "---" for name in header) + "|"
    )
    print("\n".join(rows(results, against, names, labels)))


if __name__ == "__main__":
    main()
