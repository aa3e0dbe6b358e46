"""Sweeps: many runs of one experiment with one setting varied.

Delay sweep (the paper's future work): a sensor-to-actuator delay of k control samples, for
k·T_c from 0 to a maximum, for every controller of the file. A controller *tolerates* a delay
when its run does not diverge and its aggregate ITAE stays within ``threshold`` × its
delay-free ITAE; its margin is the largest delay below the first one it does not tolerate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import ContinuousController
from .errors import ConfigError
from .experiments import Experiment, run_experiments


@dataclass
class DelaySweep:
    """ITAE against delay per controller (NaN where a run diverged)."""

    experiment: str
    delays_ms: np.ndarray
    itae: dict[str, np.ndarray] = field(default_factory=dict)
    diverged: dict[str, np.ndarray] = field(default_factory=dict)
    threshold: float = 2.0
    skipped: dict[str, str] = field(default_factory=dict)

    def margin_ms(self, name: str) -> float | None:
        """Largest tolerated delay before the first untolerated one (None: even 0 fails)."""
        base = self.itae[name][0]
        tolerated = ~self.diverged[name] & (self.itae[name] <= self.threshold * base)
        if not tolerated[0]:
            return None
        failing = np.nonzero(~tolerated)[0]
        last = (failing[0] - 1) if failing.size else len(tolerated) - 1
        return float(self.delays_ms[last])

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "threshold": self.threshold,
            "delays_ms": self.delays_ms.tolist(),
            "controllers": {
                name: {
                    "itae": [None if math.isnan(v) else v for v in self.itae[name].tolist()],
                    "diverged": self.diverged[name].tolist(),
                    "margin_ms": self.margin_ms(name),
                }
                for name in self.itae
            },
            "skipped": self.skipped,
        }


def delay_sweep(
    experiment: Experiment,
    *,
    max_ms: float,
    step_ms: float | None = None,
    threshold: float = 2.0,
    jobs: int = 2,
    progress: Callable[[int], None] | None = None,
) -> DelaySweep:
    """Run every controller at delays 0, step, 2·step, … ≤ ``max_ms`` (default step: T_c)."""
    period_ms = experiment.config.control_period * 1e3
    step_ms = period_ms if step_ms is None else step_ms
    for name, value in (("--max-ms", max_ms), ("--step-ms", step_ms)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"expected a delay >= 0 ms, got {value:g}", field=name)
    if step_ms <= 0:
        raise ConfigError(f"expected a step > 0 ms, got {step_ms:g}", field="--step-ms")
    if not (math.isfinite(threshold) and threshold >= 1.0):
        raise ConfigError(f"expected a threshold >= 1, got {threshold:g}", field="--threshold")
    ratio = step_ms / period_ms
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"the step {step_ms:g} ms is not a whole number of control periods ({period_ms:g} ms)",
            field="--step-ms",
        )
    steps = math.floor(max_ms / step_ms + 1e-9)
    samples = [k * round(ratio) for k in range(steps + 1)]
    _, nominal = experiment.models()
    kept, skipped = [], {}
    for name in experiment.config.controllers:
        if isinstance(experiment.controller(name, nominal), ContinuousController):
            skipped[name] = "continuous-time controller: a sample delay does not apply"
        else:
            kept.append(name)
    variants = [_only(experiment.with_overrides([f"delay_samples={k}"]), kept) for k in samples]
    runs = run_experiments(variants, jobs=jobs, progress=progress)
    sweep = DelaySweep(
        experiment.name, np.array(samples) * period_ms, threshold=threshold, skipped=skipped
    )
    for name in kept:
        sweep.itae[name] = np.array(
            [
                math.nan
                if run.runs[name].result.diverged
                else run.runs[name].metrics.aggregate.itae
                for run in runs
            ]
        )
        sweep.diverged[name] = np.array([run.runs[name].result.diverged for run in runs])
    return sweep


def _only(experiment: Experiment, names: list[str]) -> Experiment:
    raw = experiment.to_dict()
    raw["controllers"] = {name: raw["controllers"][name] for name in names}
    return Experiment.from_dict(raw, source=experiment.source, overrides=())


def save_delay_sweep(sweep: DelaySweep, out_dir: str | Path) -> Path:
    """``delay_sweep.json`` and ``delay_sweep.png`` (ITAE against delay) in ``out_dir``."""
    import json

    from ._io import atomic_write_text
    from .plots import line_figure, save_figure

    out_dir = Path(out_dir)
    atomic_write_text(out_dir / "delay_sweep.json", json.dumps(sweep.to_dict(), indent=2) + "\n")
    figure = line_figure(
        sweep.delays_ms,
        sweep.itae,
        xlabel="sensor-to-actuator delay [ms]",
        ylabel="ITAE (aggregate)",
        title=f"{sweep.experiment}: ITAE against delay (gaps: diverged)",
        logy=True,
    )
    return save_figure(figure, out_dir / "delay_sweep.png")
