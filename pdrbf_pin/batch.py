"""The batched engine: many runs in lock-step, each with its own plant.

State and controller arithmetic are ``(B, n)`` numpy arrays, one row per run, so every
vector operation is paid once for the whole batch. The dynamics stay in Pinocchio: one
``pin.aba`` per run and integrator stage, each run with its own model. (Pinocchio's
``abaInParallel`` evaluates all columns with the model of the thread that takes them, so it
cannot give each run its own plant; see ``benchmarks/batch.py`` for what was measured.)

The maths, the timing (zero-order hold, adaptation once per sample after the torque) and the
logging match :func:`pdrbf_pin.simulation.simulate` run by run; the batched results equal
the single-run engine's to round-off (tests check ≤ 1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np
import pinocchio as pin

from .controllers import PDController, PDGravityController, RBFNNController
from .controllers.base import Controller
from .errors import SimulationError
from .model import ArmModel
from .references import Reference
from .simulation import Disturbance, SimulationResult, SimulationSettings


def batchable(controller: Controller) -> TypeGuard[PDController]:
    """Whether :class:`BatchController` has a vectorised form of ``controller``'s law."""
    if isinstance(controller, RBFNNController):
        return controller.layout == "per_joint"
    return isinstance(controller, PDController)


class BatchController:
    """One controller law applied to B runs at once (PD, PD+G or the per-joint RBFNN).

    Built from a single-run controller, whose parameters it takes; the nominal model (for Ĝ)
    is shared by every run, as in a Monte Carlo over plants.
    """

    def __init__(self, template: Controller, batch: int):
        if not batchable(template):
            raise SimulationError(
                f"the batched engine has no vectorised {template.kind!r} controller "
                "(PD, PD+G and the per_joint PD+G+RBFNN have one)"
            )
        self.template = template
        self.batch, self.n = batch, template.n
        self.kp, self.kd = template.kp, template.kd
        self.gravity = isinstance(template, PDGravityController)
        self.rbf = template if isinstance(template, RBFNNController) else None
        if self.gravity:
            nominal = template.nominal  # type: ignore[attr-defined]
            self._model, self._data = nominal.model, nominal.new_data()
        if self.rbf is not None:
            self.weights = np.broadcast_to(
                self.rbf.initial_weights, (batch, *self.rbf.initial_weights.shape)
            ).copy()
        self.samples = 0

    def compute(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Torques ``(B, n)`` and the signals of this sample (``tau_pd``, ``tau_g``, ...)."""
        error, error_rate = q_d - q, v_d - v
        tau_pd = self.kp * error + self.kd * error_rate
        signals = {"tau_pd": tau_pd}
        tau = tau_pd.copy()
        if self.gravity:
            tau_g = np.array(
                [pin.computeGeneralizedGravity(self._model, self._data, row) for row in q]
            )
            signals["tau_g"] = tau_g
            tau = tau + tau_g
        if self.rbf is not None:
            scale = self.rbf.error_scale
            x = np.stack([error / scale[:, 0], error_rate / scale[:, 1]], axis=-1)  # (B, n, 2)
            difference = x[:, :, None, :] - self.rbf.centres[None]  # (B, n, M, 2)
            squared = difference[..., 0] ** 2 + difference[..., 1] ** 2
            self._phi = np.exp(squared * self.rbf._gamma)  # (B, n, M)
            tau_nn = np.einsum("bjm,bjm->bj", self.weights, self._phi)
            signals["tau_nn"] = tau_nn
            signals["weights"] = self.weights.copy()
            tau = tau + tau_nn
            self._tau_pd = tau_pd
        return tau, signals

    def commit(self) -> None:
        """Adapt once per sample, after the torque (eq. 12, with the optional leakage)."""
        if self.rbf is not None:
            alpha, leakage = self.rbf.alpha, self.rbf.leakage
            self.weights += alpha * (self._tau_pd[:, :, None] * self._phi) - alpha * leakage * (
                self.weights
            )
        self.samples += 1


@dataclass
class BatchResult:
    """B runs at the control rate. Arrays are ``(B, K, n)``; runs that diverged stop early
    (their rows after ``last[b]`` are NaN) and say when and why."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    disturbance: np.ndarray
    last: np.ndarray
    reasons: list[str | None]
    controller: str

    def run(self, index: int) -> SimulationResult:
        """Run ``index`` as a :class:`SimulationResult` (for metrics, plots, export)."""
        count = int(self.last[index]) + 1
        reason = self.reasons[index]
        return SimulationResult(
            t=self.t[:count],
            q=self.q[index, :count],
            v=self.v[index, :count],
            q_d=self.q_d[:count],
            v_d=self.v_d[:count],
            a_d=self.a_d[:count],
            tau=self.tau[index, :count],
            disturbance=self.disturbance[:count],
            controller=self.controller,
            duration=float(self.t[-1]),
            diverged=reason is not None,
            diverged_at=float(self.t[count - 1]) if reason is not None else None,
            reason=reason,
            adaptation_steps=count,
        )


def simulate_batch(
    plants: Sequence[ArmModel],
    controller: Controller,
    reference: Reference,
    settings: SimulationSettings,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Disturbance | None = None,
    name: str | None = None,
) -> BatchResult:
    """Run ``controller``'s law on every plant of ``plants`` in lock-step.

    Args:
        plants: One model per run (same joint count).
        controller: A single-run controller whose law and parameters are used for every run.
        reference, settings, q0, v0, disturbance: As :func:`~pdrbf_pin.simulation.simulate`
            (shared by all runs; RK4 or semi-implicit Euler, no delay).
    """
    batch, n = len(plants), controller.n
    if batch == 0:
        raise SimulationError("no plant to simulate")
    if any(plant.n != n for plant in plants) or reference.n != n:
        raise SimulationError(f"every plant and the reference must have {n} joints")
    if settings.delay_samples:
        raise SimulationError("the batched engine has no delay", field="delay_samples")
    law = BatchController(controller, batch)
    samples, substeps, h = settings.samples, settings.substeps, settings.step
    times = np.arange(samples + 1) * settings.control_period
    q_d, v_d, a_d = reference.evaluate(times)
    plant_times = np.arange(samples * substeps + 1) * h
    dist = (
        np.zeros((plant_times.size, n))
        if disturbance is None
        else disturbance.sample(plant_times, n)
    )

    q = np.tile(np.zeros(n) if q0 is None else np.asarray(q0, float), (batch, 1))
    v = np.tile(np.zeros(n) if v0 is None else np.asarray(v0, float), (batch, 1))
    q_log = np.full((batch, samples + 1, n), np.nan)
    v_log, tau_log = q_log.copy(), q_log.copy()
    damping = np.array([plant.damping for plant in plants])  # (B, n)
    alive = np.ones(batch, dtype=bool)
    last = np.full(batch, samples)
    reasons: list[str | None] = [None] * batch
    rk4 = settings.integrator == "rk4"
    aba = pin.aba
    # Fixed stage buffers and their row views, made once: the per-run loop below then only
    # calls Pinocchio (the batch's cost floor: one ABA call per run and stage).
    stage_q, stage_v, effort = np.empty((batch, n)), np.empty((batch, n)), np.empty((batch, n))
    calls = [
        (plant.model, plant.new_data(), stage_q[b], stage_v[b], effort[b])
        for b, plant in enumerate(plants)
    ]
    active = list(calls)

    def accelerations(qs: np.ndarray, vs: np.ndarray, us: np.ndarray) -> np.ndarray:
        np.copyto(stage_q, qs)
        np.copyto(stage_v, vs)
        np.subtract(us, damping * vs, out=effort)
        rows = [aba(model, data, qr, vr, er) for model, data, qr, vr, er in active]
        if len(active) == batch:
            return np.array(rows)
        out = np.zeros((batch, n))
        out[alive] = rows
        return out

    for k in range(samples + 1):
        q_log[alive, k] = q[alive]
        v_log[alive, k] = v[alive]
        tau, _ = law.compute(q, v, q_d[k], v_d[k])
        tau_log[alive, k] = tau[alive]
        law.commit()
        if k == samples:
            break
        for sub in range(substeps):
            u = tau + dist[k * substeps + sub]
            if rk4:
                a1 = accelerations(q, v, u)
                q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
                a2 = accelerations(q2, v2, u)
                q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
                a3 = accelerations(q3, v3, u)
                q4, v4 = q + h * v3, v + h * a3
                a4 = accelerations(q4, v4, u)
                q = q + h / 6.0 * (v + 2.0 * (v2 + v3) + v4)
                v = v + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)
            else:
                v = v + h * accelerations(q, v, u)
                q = q + h * v
        finite = np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1)
        speed = np.where(finite, np.abs(np.where(finite[:, None], v, 0.0)).max(axis=1), math.inf)
        newly = alive & (speed > settings.max_speed)
        for b in np.flatnonzero(newly):
            reasons[b] = (
                f"|q̇| = {speed[b]:.3g} rad/s exceeds max_speed {settings.max_speed:g} rad/s"
                if math.isfinite(speed[b])
                else "the state is not finite"
            )
            last[b] = k + 1
            q_log[b, k + 1], v_log[b, k + 1], tau_log[b, k + 1] = q[b], v[b], tau[b]
        alive &= ~newly
        if newly.any():
            active = [call for call, keep in zip(calls, alive, strict=True) if keep]
        if not alive.any():
            break
        q[~alive], v[~alive] = 0.0, 0.0  # frozen: no more dynamics for diverged runs
    return BatchResult(
        t=times,
        q=q_log,
        v=v_log,
        tau=tau_log,
        q_d=q_d,
        v_d=v_d,
        a_d=a_d,
        disturbance=dist[::substeps][: samples + 1],
        last=last,
        reasons=reasons,
        controller=name or controller.kind,
    )
