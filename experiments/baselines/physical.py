"""What keeping θ̂ physical changes (docs/paper-notes.md §10): the adaptive baselines with and
without the projection of every body's θ̂ onto a positive-definite pseudo-inertia
(``physical = true``), starting from the nominal θ or from zero, on the study's tests.

    python experiments/baselines/physical.py            # prints a Markdown table

Per run: ITAE, and over the run's samples the smallest eigenvalue of the bodies'
pseudo-inertias J(θ̂) (negative: θ̂ describes a body with a negative mass or an impossible
inertia) and the share of samples where some body is not physical.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TESTS = ("uncertainty", "sinusoid", "ur5_payload", "panda_payload")


def main() -> None:
    from pdrbf_pin.controllers.regressor import pseudo_inertia
    from pdrbf_pin.experiments import Experiment, run_controller

    print("| test | controller | θ̂(0) | projection | ITAE | min λ(J(θ̂)) | samples non-physical |")
    print("|---|---|---|---|---:|---:|---:|")
    for test in TESTS:
        base = Experiment.load(HERE / f"{test}.toml").build()
        for name in ("adaptive_gravity", "slotine_li"):
            for initial in ("nominal", "zero"):
                for physical in (False, True):
                    setup = base.with_overrides(
                        [
                            f"controllers.{name}.initial_parameters={initial}",
                            f"controllers.{name}.physical={str(physical).lower()}",
                        ]
                    )
                    run = run_controller(setup, name)
                    theta = run.result.signals["theta_hat"]
                    n = setup.plant.n
                    values = np.linalg.eigvalsh(pseudo_inertia(theta.reshape(-1, n, 10)))
                    smallest = values.min(axis=-1).reshape(len(theta), n)
                    # After the first update (θ̂(0) = 0 is the degenerate J = 0).
                    later = smallest[1:]
                    share = float(np.mean(np.any(later < 0, axis=1)))
                    itae = run.metrics.index("itae")
                    shown = "diverged" if itae is None else f"{itae:.4g}"
                    print(
                        f"| {test} | {name} | {initial} | {'yes' if physical else 'no'} "
                        f"| {shown} | {later.min():.3g} | {100 * share:.0f} % |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
