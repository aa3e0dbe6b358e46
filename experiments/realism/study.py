"""How PD+G and PD+G+RBFNN degrade with each non-ideality of a real arm.

For the paper's step test (step.toml) and the UR5 payload test (payload.toml), each effect
alone on top of the ideal plant, then all together; prints a Markdown table of the aggregate
ITAE of each controller and its change against the ideal run, and the wall time.

    python experiments/realism/study.py [--json]

Effects (``--set`` overrides of the experiment files, so any of them can be rerun with
``pdrbf run FILE --set ...``):
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pdrbf_pin.experiments import Experiment, run_experiment

HERE = Path(__file__).resolve().parent

#: effect -> overrides, per test (the UR5 needs its own magnitudes: 6 joints, 150/28 N·m).
EFFECTS: dict[str, dict[str, list[str]]] = {
    "ideal": {"step": [], "payload": []},
    "saturation (URDF effort limits)": {
        "step": ["actuators.saturation=true"],
        "payload": ["actuators.saturation=true"],
    },
    "tight actuators (step: 30/10 N·m; UR5: 20 % of its limits)": {
        "step": ["actuators.saturation=true", "actuators.effort_limit=[30.0, 10.0]"],
        "payload": [
            "actuators.saturation=true",
            "actuators.effort_limit=[30.0, 30.0, 30.0, 5.6, 5.6, 5.6]",
        ],
    },
    "Coulomb friction 2 N·m a joint (step) / 1 N·m (UR5)": {
        "step": [
            "actuators.friction=true",
            "plant.set.joint1.friction=2.0",
            "plant.set.joint2.friction=2.0",
        ],
        "payload": ["actuators.friction=true"]
        + [
            f"plant.set.{joint}.friction=1.0"
            for joint in (
                "shoulder_pan_joint",
                "shoulder_lift_joint",
                "elbow_joint",
                "wrist_1_joint",
                "wrist_2_joint",
                "wrist_3_joint",
            )
        ],
    },
    "position noise σ = 1 mrad, velocity noise σ = 10 mrad/s": {
        "step": ["sensing.position_noise=1e-3", "sensing.velocity_noise=1e-2"],
        "payload": ["sensing.position_noise=1e-3", "sensing.velocity_noise=1e-2"],
    },
    "encoder 4096 counts/rev, velocity by differencing": {
        "step": ["sensing.counts_per_revolution=4096", 'sensing.velocity="difference"'],
        "payload": ["sensing.counts_per_revolution=4096", 'sensing.velocity="difference"'],
    },
    "encoder 4096 counts/rev, differenced velocity low-passed at 50 Hz": {
        "step": [
            "sensing.counts_per_revolution=4096",
            'sensing.velocity="difference"',
            "sensing.cutoff_hz=50.0",
        ],
        "payload": [
            "sensing.counts_per_revolution=4096",
            'sensing.velocity="difference"',
            "sensing.cutoff_hz=50.0",
        ],
    },
    "delay 2 ms": {"step": ["delay_samples=2"], "payload": ["delay_samples=2"]},
}
# Without the velocity sensor's noise: the encoder's differenced velocity replaces that sensor.
EFFECTS["all of the above (tight actuators)"] = {
    test: [
        item
        for name, sets in EFFECTS.items()
        if name != "ideal"
        for item in sets[test]
        if not item.startswith("sensing.velocity_noise")
    ]
    for test in ("step", "payload")
}
__doc__ += "\n".join(f"    {name}" for name in EFFECTS) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    rows = []
    for test in ("step", "payload"):
        base: dict[str, float] = {}
        for effect, sets in EFFECTS.items():
            overrides = sets[test]
            # "all of the above" repeats keys: the last value of each wins, as on the CLI.
            start = time.perf_counter()
            run = run_experiment(Experiment.load(HERE / f"{test}.toml", overrides))
            wall = time.perf_counter() - start
            row: dict[str, object] = {"test": test, "effect": effect, "wall_s": round(wall, 2)}
            for name, controller in run.runs.items():
                itae = controller.metrics.aggregate.itae
                if controller.diverged or itae is None:
                    row[name] = None
                    row[f"{name}_change_pct"] = None
                    continue
                if effect == "ideal":
                    base[name] = itae
                row[name] = itae
                row[f"{name}_change_pct"] = 100.0 * (itae - base[name]) / base[name]
            rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| test | effect | PD+G ITAE | change | PD+G+RBFNN ITAE | change | wall [s] |")
    print("|---|---|---:|---:|---:|---:|---:|")

    def cell(value: object, percent: bool = False) -> str:
        if value is None:
            return "diverged"
        return f"{value:+.1f} %" if percent else f"{value:.4g}"

    for row in rows:
        print(
            f"| {row['test']} | {row['effect']} | {cell(row['pdg'])} | "
            f"{cell(row['pdg_change_pct'], True)} | {cell(row['pdg_rbfnn'])} | "
            f"{cell(row['pdg_rbfnn_change_pct'], True)} | {row['wall_s']} |"
        )


if __name__ == "__main__":
    main()
