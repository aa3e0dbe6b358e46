"""Two more user controllers of docs/controllers.md: a learning one written per run, and the
same law written in batched form (the engine then runs B plants in one call per sample)."""

# mypy: disable-error-code="no-untyped-def"

from __future__ import annotations

import numpy as np

from pdrbf_pin.controllers import Controller
from pdrbf_pin.plant import ModelBatch


class PDGLearnedBias(Controller):
    """PD+G plus a learned constant torque b per joint (an integral action on the PD torque):

        τ = K_p e + K_d ė + Ĝ(q) + b,   b ← b + T_c · rate · (K_p e + K_d ė)

    once per control sample, after the torque. Args: kp [N·m/rad], kd [N·m·s/rad], rate [1/s],
    period T_c [s] (the experiment's control period must match).
    """

    kind = "pdg_learned_bias"

    def __init__(self, nominal, kp, kd, rate=1.0, period=1e-3):
        super().__init__(nominal.n)
        self.nominal = nominal  # the model the controller believes; never the plant
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.rate, self.period = float(rate), float(period)
        self.bias = np.zeros(self.n)
        self._pd = np.zeros(self.n)

    def reset(self) -> None:
        # Called before every run: the initial state, and the signals to log (name → value
        # of the shape logged at every sample; the engine reads the names here).
        super().reset()
        self.bias = np.zeros(self.n)
        zeros = np.zeros(self.n)
        self.signals = {"tau_pd": zeros, "tau_g": zeros, "bias": zeros}

    def _torque(self, q, v, q_d, v_d, a_d):
        self._pd = self.kp * (q_d - q) + self.kd * (v_d - v)
        gravity = self.nominal.gravity(q)
        self.signals = {"tau_pd": self._pd, "tau_g": gravity, "bias": self.bias.copy()}
        return self._pd + gravity + self.bias

    def _adapt(self) -> None:
        self.bias += self.period * self.rate * self._pd


class BatchedPDGLearnedBias(Controller):
    """:class:`PDGLearnedBias` in batched form: state ``(B, n)``, one call for B runs."""

    kind = "pdg_learned_bias_batched"

    def __init__(self, nominal, kp, kd, rate=1.0, period=1e-3):
        super().__init__(nominal.n)
        self.nominal = nominal
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.rate, self.period = float(rate), float(period)

    def _allocate(self, batch: int) -> None:
        self.bias = np.zeros((batch, self.n))
        self.tau_pd = np.zeros((batch, self.n))
        self.tau_g = np.zeros((batch, self.n))
        self._gravity = ModelBatch(self.nominal.model, batch, threads=self.threads)
        self.batch_signals = {"tau_pd": self.tau_pd, "tau_g": self.tau_g, "bias": self.bias}

    def _torque_batch(self, q, v, q_d, v_d, a_d):
        self.tau_pd[...] = self.kp * (q_d - q) + self.kd * (v_d - v)
        self._gravity.gravity(q, self.tau_g)
        return self.tau_pd + self.tau_g + self.bias

    def _adapt_batch(self) -> None:
        self.bias += self.period * self.rate * self.tau_pd
