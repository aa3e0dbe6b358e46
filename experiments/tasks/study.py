"""The three task experiments, each controller's ITAE with and without the payload, with
ideal sensors and with a 4096 counts/rev encoder whose velocity is either differenced or a
second-order filtered derivative.

    python experiments/tasks/study.py [--json] [--jobs N]

Every cell is a ``--set`` variant of a file here, so any of them reruns as
``pdrbf run experiments/tasks/FILE.toml --set ...`` (the overrides are printed with --json).
The UR5 and Panda files carry their payload events; the CSV experiment's payload (0.5 kg at
the tool, t = 1.5 s to 4.5 s) is added here. "none" removes the events.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pdrbf_pin.experiments import Experiment, run_experiments

HERE = Path(__file__).resolve().parent

TASKS = ("ur5_pick_place", "panda_reach", "csv_trajectory")
#: task -> the overrides that give it its payload event (the file's own where it has one).
PAYLOAD: dict[str, list[str]] = {
    "ur5_pick_place": [],
    "panda_reach": [],
    "csv_trajectory": [
        'events=[{kind = "payload", time = 1.5, frame = "tool", mass = 0.5, release = 4.5}]'
    ],
}
NO_PAYLOAD = ["events=[]"]
ENCODER = ["sensing.counts_per_revolution=4096"]
#: sensing -> overrides.
SENSING: dict[str, list[str]] = {
    "ideal": [],
    "4096, difference": [*ENCODER, 'sensing.velocity="difference"'],
    "4096, filtered 100 Hz": [
        *ENCODER,
        'sensing.velocity="filtered"',
        "sensing.cutoff_hz=100.0",
        "sensing.damping=0.7071",
    ],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    args = parser.parse_args()
    cells = [
        (task, payload, sensing, [*(PAYLOAD[task] if payload == "payload" else NO_PAYLOAD), *sets])
        for task in TASKS
        for payload in ("payload", "none")
        for sensing, sets in SENSING.items()
    ]
    start = time.perf_counter()
    runs = run_experiments(
        [Experiment.load(HERE / f"{task}.toml", sets) for task, _, _, sets in cells],
        jobs=args.jobs,
    )
    wall = time.perf_counter() - start
    rows = []
    for (task, payload, sensing, sets), run in zip(cells, runs, strict=True):
        for name, controller in run.runs.items():
            itae = None if controller.diverged else controller.metrics.aggregate.itae
            rows.append(
                {"task": task, "payload": payload, "sensing": sensing, "controller": name,
                 "itae": itae, "overrides": sets}
            )  # fmt: skip
    if args.json:
        print(json.dumps({"rows": rows, "wall_s": round(wall, 1)}, indent=2))
        return
    columns = [(payload, sensing) for payload in ("payload", "none") for sensing in SENSING]
    print("| task | controller | " + " | ".join(f"{p}: {s}" for p, s in columns) + " |")
    print("|---|---|" + "---:|" * len(columns))
    for task in TASKS:
        for name in ("pdg", "pdg_rbfnn", "slotine_li"):
            cells_text = []
            for payload, sensing in columns:
                (row,) = (
                    r for r in rows
                    if (r["task"], r["controller"], r["payload"], r["sensing"])
                    == (task, name, payload, sensing)
                )  # fmt: skip
                cells_text.append("diverged" if row["itae"] is None else f"{row['itae']:.4g}")
            print(f"| {task} | {name} | " + " | ".join(cells_text) + " |")
    print(f"\n{len(cells)} experiments, {len(rows)} runs in {wall:.0f} s")


if __name__ == "__main__":
    main()
