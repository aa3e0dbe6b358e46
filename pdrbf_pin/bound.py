"""The ultimate-bound check applied to a results directory (CLI glue for verification)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .controllers import FilteredRBFController, RBFNNController
from .errors import ResultsError
from .experiments import load_results
from .verification import BoundReport, ultimate_bound


def check_bound_in_results(
    directory: str | Path, names: Sequence[str] = (), window: float = 0.5
) -> list[BoundReport]:
    """Bound reports (and ``figures/bound_NAME.png``) for the learning runs of ``directory``.

    For ``pdg_rbfnn`` runs, K_d and Λ = K_d⁻¹K_p come from its PD gains (its torque is
    K_d s + Ĝ + Wᵀφ with that Λ); its learning law is eq. (12), not the analysed eq. (30).
    """
    from .names import label
    from .plots import line_figure, save_figure

    directory = Path(directory)
    experiment, runs = load_results(directory)
    setup = experiment.build()
    plant, nominal = setup.plant, setup.nominal
    chosen = list(names) or [
        name
        for name, config in setup.config.controllers.items()
        if config.type in ("pdg_rbfnn", "rbfnn_filtered") and name in runs
    ]
    if not chosen:
        raise ResultsError("no pdg_rbfnn or rbfnn_filtered run to check", source=directory)
    reports = []
    for name in chosen:
        if name not in runs:
            raise ResultsError(f"no trajectory for controller {name!r}", source=directory)
        controller = setup.controller(name)
        if isinstance(controller, RBFNNController):
            kd, lam = controller.kd, controller.kp / controller.kd
        elif isinstance(controller, FilteredRBFController):
            kd, lam = controller.kd, controller.lam
        else:
            raise ResultsError(
                f"controller {name!r} has no RBF network; the bound needs pdg_rbfnn or "
                "rbfnn_filtered",
                source=directory,
            )
        result = runs[name]
        report = ultimate_bound(
            result, plant, nominal, kd=kd, lam=lam, basis=controller.basis, window=window
        )
        reports.append(report)
        s_norm = np.linalg.norm(result.v_d - result.v + lam * (result.q_d - result.q), axis=1)
        figure = line_figure(
            result.t,
            {
                f"‖s(t)‖ {label(name)}": s_norm,
                "ε̄ / λmin(K_d)": np.full_like(s_norm, report.s_bound),
            },
            xlabel="t [s]",
            ylabel="[rad/s]",
            title=f"{experiment.name}: filtered error against the ultimate bound (eq. 35)",
            logy=True,
        )
        save_figure(figure, directory / "figures" / f"bound_{name}.png")
    return reports
