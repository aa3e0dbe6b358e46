"""What a simulation returns: :class:`SimulationResult` (B runs, a run axis on every signal)
and its single-run view :class:`RunResult`, with their export (npz, CSV, pandas) and plots."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ResultsError
from ..metrics import Metrics, compute_metrics


@dataclass
class RunResult:
    """One run's time series at the control rate, ``(K, ...)`` with K = N + 1 samples (fewer if
    diverged): the single-run view of a :class:`SimulationResult`.

    Attributes:
        t: Sample times [s], ``(K,)``.
        q, v: Plant joint positions [rad] and velocities [rad/s], ``(K, n)``.
        q_d, v_d, a_d: Reference at the samples, ``(K, n)``.
        tau: Controller torque [N·m] held from each sample, ``(K, n)``.
        disturbance: τ_dist at the samples [N·m], ``(K, n)``.
        tau_applied: The torque the plant received, clipped to ``effort_limit`` [N·m],
            ``(K, n)``; ``None`` without saturation (it is then ``tau``).
        effort_limit: The plant's effort limits [N·m] ``(n,)`` (+inf: none), when known.
        speed_limit: The plant's speed limits [rad/s] ``(n,)`` (+inf: none), when known.
        position_range: The plant's joint ranges [rad] ``(2, n)``: lower, upper (±inf: none),
            when known.
        signals: Controller internals (``tau_pd``, ``tau_g``, ``tau_nn``, ``weights``), each
            ``(K, ...)``.
        controller: Controller name; ``plant``: plant description.
        diverged: Whether the run stopped early; ``diverged_at`` [s] and ``reason`` say why.
        adaptation_steps: Learning-law updates performed (one per sample).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    tau: np.ndarray
    disturbance: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    tau_applied: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    speed_limit: np.ndarray | None = None
    position_range: np.ndarray | None = None
    controller: str = ""
    plant: str = ""
    duration: float = 0.0
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None
    adaptation_steps: int = 0

    @property
    def error(self) -> np.ndarray:
        """e = q_d - q [rad], ``(K, n)``."""
        return self.q_d - self.q

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    # -- export -------------------------------------------------------------------------

    _SERIES = ("t", "q", "v", "q_d", "v_d", "a_d", "tau", "disturbance")

    def to_npz(self, path: str | Path) -> Path:
        """Save every series and the run's status as a compressed ``.npz`` (atomically)."""
        import io

        from .._io import atomic_write_bytes

        arrays = {name: getattr(self, name) for name in self._SERIES}
        arrays.update({f"signal_{name}": value for name, value in self.signals.items()})
        for name in ("tau_applied", "effort_limit", "speed_limit", "position_range"):
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
        meta = {
            "controller": self.controller,
            "plant": self.plant,
            "duration": self.duration,
            "diverged": self.diverged,
            "diverged_at": self.diverged_at,
            "reason": self.reason,
            "adaptation_steps": self.adaptation_steps,
        }
        import json

        arrays["meta"] = np.array(json.dumps(meta))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return atomic_write_bytes(path, buffer.getvalue())

    @classmethod
    def from_npz(cls, path: str | Path) -> RunResult:
        """Load a result written by :meth:`to_npz`."""
        import json

        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:
            raise ResultsError("file not found", source=path) from None
        except (OSError, ValueError) as exc:
            raise ResultsError(f"not a trajectory file ({exc})", source=path) from None
        missing = [name for name in (*cls._SERIES, "meta") if name not in arrays]
        if missing:
            raise ResultsError(f"missing series {missing}", source=path)
        meta = json.loads(str(arrays.pop("meta")))
        signals = {
            name[len("signal_") :]: arrays.pop(name)
            for name in list(arrays)
            if name.startswith("signal_")
        }
        return cls(
            **{name: arrays[name] for name in cls._SERIES},
            signals=signals,
            tau_applied=arrays.get("tau_applied"),
            effort_limit=arrays.get("effort_limit"),
            speed_limit=arrays.get("speed_limit"),
            position_range=arrays.get("position_range"),
            **meta,
        )

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (``q_1``, ``tau_nn_2``, ``weights_1_3``, ...), each ``(K,)``."""
        columns: dict[str, np.ndarray] = {"t": self.t}
        named = {name: getattr(self, name) for name in self._SERIES if name != "t"}
        if self.tau_applied is not None:
            named["tau_applied"] = self.tau_applied
        named["error"] = self.error
        named.update(self.signals)
        for name, series in named.items():
            flat = series.reshape(series.shape[0], -1)
            indices = np.ndindex(*series.shape[1:])
            for column, index in zip(flat.T, indices, strict=True):
                suffix = "_".join(str(i + 1) for i in index)
                columns[f"{name}_{suffix}"] = column
        return columns

    def to_csv(self, path: str | Path) -> Path:
        """Save :meth:`columns` as CSV (atomically)."""
        from .._io import atomic_write_text

        columns = self.columns()
        header = ",".join(columns)
        table = np.column_stack(list(columns.values()))
        lines = [header, *(",".join(f"{value:.17g}" for value in row) for row in table)]
        return atomic_write_text(path, "\n".join(lines) + "\n")

    def to_pandas(self) -> Any:
        """:meth:`columns` as a ``pandas.DataFrame`` indexed by time (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ResultsError(
                "pandas is not installed; install it with `pip install pandas`"
            ) from None
        columns = self.columns()
        return pd.DataFrame(columns).set_index("t")

    def plot(self, joints: list[int] | None = None) -> Any:
        """A matplotlib figure of q vs q_d, the error and the torque per joint."""
        from ..plots import plot_result

        return plot_result(self, joints)


@dataclass
class SimulationResult:
    """B runs in lock-step, at the control rate: the result of :func:`simulate`.

    ``result[i]`` (or :meth:`run`) is run i's :class:`RunResult`. Trajectories are kept with
    ``log="full"``; with ``log="metrics"`` only the streamed :attr:`streamed_metrics` are.

    Attributes:
        t: Sample times [s], ``(K,)``.
        q_d, v_d, a_d: Reference at the samples, ``(K, n)``; ``disturbance``: τ_dist, ``(K, n)``.
        q, v, tau: Per run, ``(B, K, n)`` [rad], [rad/s], [N·m]; NaN after a run's last sample.
            ``None`` with ``log="metrics"``.
        signals: Controller internals per run, each ``(B, K, ...)`` (empty with metrics only).
        last: Index of each run's last sample, ``(B,)`` (K - 1 unless it diverged).
        reasons: Why each run diverged (``None``: it did not).
        adaptation_steps: Learning-law updates performed per run, ``(B,)``.
        controller: Controller name; ``plants``: each run's plant description.
        streamed_metrics: Per run, the indices accumulated during the run (``log="metrics"``).
        native: Whether the compiled plant step ran; ``threads``: its thread count.
        kernels: Its ABA, ``"generated"`` or ``"numeric"`` (:attr:`PlantBatch.kernels`);
            kernels_reason: why the numeric one (``""`` on the generated one).
    """

    t: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    disturbance: np.ndarray
    q: np.ndarray | None
    v: np.ndarray | None
    tau: np.ndarray | None
    signals: dict[str, np.ndarray]
    last: np.ndarray
    reasons: list[str | None]
    adaptation_steps: np.ndarray
    controller: str
    plants: tuple[str, ...]
    duration: float
    streamed_metrics: list[Metrics] | None = None
    native: bool = False
    threads: int = 1
    tau_applied: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    kernels: str = "numeric"
    kernels_reason: str = ""
    #: Each run's speed limits [rad/s] ``(B, n)`` and joint ranges [rad] ``(B, 2, n)``.
    speed_limit: np.ndarray | None = None
    position_range: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.last.shape[0])

    def __getitem__(self, index: int) -> RunResult:
        return self.run(index)

    def __iter__(self) -> Iterator[RunResult]:
        return (self.run(index) for index in range(len(self)))

    @property
    def diverged(self) -> np.ndarray:
        """Whether each run diverged, ``(B,)``."""
        return np.array([reason is not None for reason in self.reasons])

    def run(self, index: int) -> RunResult:
        """Run ``index`` as a :class:`RunResult` (for metrics, plots, export)."""
        if self.q is None or self.v is None or self.tau is None:
            raise ResultsError(
                "this result kept only its metrics (log='metrics'); simulate with "
                "log='full' for trajectories"
            )
        if not -len(self) <= index < len(self):
            raise IndexError(f"run {index} of {len(self)}")
        index %= len(self)
        count = int(self.last[index]) + 1
        reason = self.reasons[index]
        return RunResult(
            t=self.t[:count],
            q=self.q[index, :count],
            v=self.v[index, :count],
            q_d=self.q_d[:count],
            v_d=self.v_d[:count],
            a_d=self.a_d[:count],
            tau=self.tau[index, :count],
            disturbance=self.disturbance[:count],
            signals={name: log[index, :count] for name, log in self.signals.items()},
            tau_applied=None if self.tau_applied is None else self.tau_applied[index, :count],
            effort_limit=None if self.effort_limit is None else self.effort_limit[index],
            speed_limit=None if self.speed_limit is None else self.speed_limit[index],
            position_range=None if self.position_range is None else self.position_range[index],
            controller=self.controller,
            plant=self.plants[index],
            duration=self.duration,
            diverged=reason is not None,
            diverged_at=float(self.t[count - 1]) if reason is not None else None,
            reason=reason,
            adaptation_steps=int(self.adaptation_steps[index]),
        )

    def metrics(
        self, *, aggregation: str = "sum", step_instants: np.ndarray | None = None
    ) -> list[Metrics]:
        """Each run's indices: the streamed ones, or computed from the kept trajectories."""
        if self.streamed_metrics is not None:
            if self.streamed_metrics and self.streamed_metrics[0].aggregate.aggregation != (
                aggregation
            ):
                raise ResultsError(
                    f"the metrics were streamed with aggregation "
                    f"{self.streamed_metrics[0].aggregate.aggregation!r}, not {aggregation!r}"
                )
            return list(self.streamed_metrics)
        return [
            compute_metrics(run, aggregation=aggregation, step_instants=step_instants)
            for run in self
        ]
