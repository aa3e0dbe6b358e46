"""The reproduction report's words: what each table and figure shows, generated from the data.

Every number in these sentences is computed from the runs the report tabulates (or from the
models and gains they used); nothing is typed in. So is every qualitative word (heavier,
over-compensates, faster, lags, drifts, below the printed value, sensitive, ...): each is chosen
by a comparison against a named threshold of this module (:data:`SAME_WITHIN`,
:data:`IN_PHASE_FRACTION`, :data:`DRIFT_FRACTION`, :data:`LEARNED_FRACTION`, ...; the paper's
:data:`~pdrbf_pin.agreement.FLAG_THRESHOLD` for "the printed value", the round-off
:data:`~pdrbf_pin.roundoff.SPREAD_THRESHOLD` for "sensitive to round-off"), and a comparison
within its threshold says "about the same" rather than pick a side. Each function returns
sentences, or none when the data do not support the statement (a diverged run, a missing
controller): the report then says less rather than something untrue.
``docs/paper-notes.md`` keeps the long form.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .agreement import FLAG_THRESHOLD, closest_variant
from .controllers.pd import PDController
from .experiments import ControllerRun, Setup, step_amplitudes
from .metrics import integral_indices, weight_norm
from .model import ArmModel
from .names import INDEX_LABELS, label
from .references import SinusoidReference
from .report_glossary import total_mass
from .roundoff import SPREAD_THRESHOLD, RoundoffEnsemble, quantity_label, spread_text
from .simulation import RunResult, StepDisturbance

if TYPE_CHECKING:
    # Annotations only: the reproduction calls these diagnoses, never the other way.
    from .reproduction import Comparison, Reproduction, SensitivityRow

#: Flagged values named in a table's diagnosis, the largest differences first.
MISSES_SHOWN = 2
#: Window of the tracking-loss analysis [s] (one period of the paper's 1 Hz reference).
TRACKING_WINDOW = 1.0
#: A window's RMS error beyond this multiple of the best window's counts as lost tracking.
LOSS_FACTOR = 3.0
#: Tolerance of "the network has learned −d": |τ_NN + d| within this fraction of |d|.
LEARNED_FRACTION = 0.1
#: The last part of a run taken as its end state [s].
END_WINDOW = 1.0
#: Two quantities whose relative difference is within this fraction (of the larger magnitude)
#: are "about the same" in the report's words: masses, gravity moments, loop speeds, errors.
SAME_WITHIN = 0.02
#: A delay of the response behind the reference below this fraction of the reference's period
#: is "in phase" (1 %: 3.6°); beyond it the response lags (or leads).
IN_PHASE_FRACTION = 0.01
#: ‖W‖ changing over the last tenth of a run by more than this fraction of its final value per
#: run length is "still growing" (or "still falling"); less is "levelled off".
DRIFT_FRACTION = 0.01
WITHIN = f"{100 * FLAG_THRESHOLD:g} %"


def _g(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}"


def _vector(values: Sequence[float] | np.ndarray, digits: int = 3) -> str:
    return "[" + ", ".join(_g(float(v), digits) for v in values) + "]"


def _pct(fraction: float, digits: int = 2) -> str:
    return f"{100 * fraction:+.{digits}g} %"


def relation(value: float, reference: float, within: float = SAME_WITHIN) -> int:
    """+1 when ``value`` exceeds ``reference`` by more than ``within`` (a fraction of the larger
    magnitude), −1 when it falls short by as much, 0 when they are about the same: the one
    comparison behind every qualitative word of the report."""
    if not (math.isfinite(value) and math.isfinite(reference)):
        raise ValueError(f"no relation between {value} and {reference}")
    scale = max(abs(value), abs(reference))
    if scale == 0.0 or abs(value - reference) <= within * scale:
        return 0
    return 1 if value > reference else -1


def _side(side: int, above: str, below: str, same: str) -> str:
    """The word of a :func:`relation`."""
    return above if side > 0 else below if side < 0 else same


def _ratio(value: float, reference: float) -> str:
    """``"0.12×"``: ``value`` as a multiple of ``reference``."""
    return f"{_g(value / reference, 2)}×" if reference != 0.0 else "–"


_UNIT = re.compile(r"^(.*) \[(.+)\]$")


def _quantity_value(row: Comparison, value: float) -> str:
    """``"θ1 settling time 1.051 s"`` from the label ``"θ1 settling time [s]"``."""
    match = _UNIT.match(row.quantity)
    if match is None:
        return f"{row.quantity} {_g(value)}"
    return f"{match.group(1)} {_g(value)} {match.group(2)}"


def _paper_value(row: Comparison) -> str:
    match = _UNIT.match(row.quantity)
    unit = "" if match is None else f" {match.group(2)}"
    return f"{_g(row.paper)}{unit}"


# ---------------------------------------------------------------------------- agreement


def agreement(rows: Sequence[Comparison]) -> str:
    """How many values are within the flag threshold, per controller, with the largest gap."""
    within = sum(not row.flagged for row in rows)
    parts = []
    for controller in dict.fromkeys(row.controller for row in rows):
        own = [row for row in rows if row.controller == controller]
        ok = sum(not row.flagged for row in own)
        gaps = [abs(row.relative_difference) for row in own if row.relative_difference is not None]
        largest = f", largest relative difference {100 * max(gaps):.3g} %" if gaps else ""
        parts.append(f"{label(controller)} {ok}/{len(own)}{largest}")
    near_zero = [row for row in rows if row.absolute and row.percent]
    criterion = f"within {WITHIN}" + (
        f" (percentages near zero: within {_g(near_zero[0].tolerance)} pp)" if near_zero else ""
    )
    head = f"{within} of {len(rows)} values are {criterion} of the paper ({'; '.join(parts)})"
    miss = misses(rows)
    return f"{head}; {miss}" if miss else f"{head}."


def misses(rows: Sequence[Comparison], shown: int = MISSES_SHOWN) -> str | None:
    """The flagged values with the largest differences, against the printed ones."""
    flagged = [row for row in rows if row.flagged and row.note is None and row.value is not None]

    flagged.sort(key=lambda row: row.severity, reverse=True)  # relative and absolute alike
    if not flagged:
        return None
    texts = []
    for row in flagged[:shown]:
        assert row.value is not None
        relative = row.relative_difference
        gap = f" ({_pct(relative, 3)})" if relative is not None else f" ({row.shown_difference})"
        value_text = (
            f"{row.quantity} {row.shown} over the round-off ensemble"
            if row.sensitive
            else _quantity_value(row, row.value)
        )  # a sensitive value: its quantiles, never four figures of one draw
        texts.append(f"{label(row.controller)} {value_text} against {_paper_value(row)}{gap}")
    more = len(flagged) - shown
    tail = f" and {more} more" if more > 0 else ""
    return f"furthest: {', '.join(texts)}{tail}."


def _usable(result: Reproduction, test: str, *controllers: str) -> list[ControllerRun] | None:
    """The runs of ``controllers`` in ``test``, or ``None`` when one is missing or diverged."""
    runs = result.runs.get(test)
    if runs is None:
        return None
    out = []
    for name in controllers:
        run = runs.runs.get(name)
        if run is None or run.diverged:
            return None
        out.append(run)
    return out


def _gains(setup: Setup, controller: str) -> tuple[np.ndarray, np.ndarray] | None:
    built = setup.controller(controller)
    if not isinstance(built, PDController):
        return None
    return np.asarray(built.kp, dtype=float), np.asarray(built.kd, dtype=float)


def _pdg_context(
    result: Reproduction, test: str
) -> tuple[Setup, ControllerRun, np.ndarray] | None:
    """The setup of ``test``, its PD+G run and PD+G's K_p [N·m/rad] (``None``: any missing,
    or the run diverged)."""
    setup = result.setups.get(test)
    runs = _usable(result, test, "pdg")
    gains = None if setup is None else _gains(setup, "pdg")
    if setup is None or runs is None or gains is None:
        return None
    return setup, runs[0], gains[0]


def _end_mean(result: RunResult, values: np.ndarray) -> np.ndarray:
    """Mean of ``values`` (``(K, ...)``) over the run's last :data:`END_WINDOW` seconds."""
    end = result.t >= result.t[-1] - END_WINDOW
    return np.asarray(values[end].mean(axis=0))


# ---------------------------------------------------------------------------- per-test reasons


def step_reason(result: Reproduction) -> list[str]:
    """The step amplitudes are fitted: which values are a check and which are not."""
    fit = result.fit
    setup = result.setups.get("step")
    if setup is None or not math.isfinite(fit.get("rms_log", math.inf)):
        return []
    amplitude = step_amplitudes(setup.config)
    # The fit's residual is keyed by the indices it fitted (and its RMS log-residual).
    labels = {INDEX_LABELS[key] for key in fit if key in INDEX_LABELS}
    fitted = [
        row
        for row in result.comparisons
        if row.test == "step" and row.controller == "pdg" and row.quantity in labels
    ]
    missed = [row for row in fitted if row.flagged]
    agree = (
        f"so its indices agree by construction (within {WITHIN})"
        if fitted and not missed
        else f"yet {len(missed)} of its {len(fitted)} fitted indices miss by more than {WITHIN}"
    )
    return [
        f"The step amplitudes ({_vector(amplitude, 4)} rad, not printed in the paper) are "
        f"fitted to the PD+G row (RMS log-residual {_g(fit['rms_log'], 2)}), {agree}; the "
        "proposed controller's row, the settling times and the overshoots are the "
        "out-of-sample check."
    ]


def sinusoid_reason(result: Reproduction) -> list[str]:
    """Joint bandwidth of PD+G against the reference frequency."""
    context = _pdg_context(result, "sinusoid")
    sine = None if context is None else context[0].reference
    if context is None or not isinstance(sine, SinusoidReference):
        return []
    setup, pdg, kp = context
    q0 = np.zeros(setup.nominal.n) if setup.q0 is None else setup.q0
    inertia = np.diag(setup.nominal.mass_matrix(q0))
    natural = np.sqrt(kp / inertia)  # [rad/s]
    reference = 2.0 * math.pi * np.asarray(sine.frequency, dtype=float)  # [rad/s]
    reference = np.broadcast_to(reference, natural.shape)
    rmse = np.array([joint.rmse for joint in pdg.metrics.joints])
    amplitude = np.abs(np.broadcast_to(np.asarray(sine.amplitude, dtype=float), natural.shape))
    sides = [relation(float(a), float(b)) for a, b in zip(natural, reference, strict=True)]
    loops = (
        f"ω_n = √(K_p/D_jj(q0)) = {_vector(natural)} rad/s against 2πf = "
        f"{_vector(reference)} rad/s"
    )
    if all(side > 0 for side in sides):
        return [
            f"PD+G's joint loops are faster than the reference ({loops}); its RMSE is "
            f"{_vector(rmse)} rad."
        ]
    words = [_side(side, "faster", "slower", "about as fast") for side in sides]
    per_joint = ", ".join(f"θ{j + 1} {word}" for j, word in enumerate(words))
    share = rmse / (amplitude / math.sqrt(2.0))  # against the reference's own RMS
    text = (
        f"PD+G's loop is not faster than the reference on every joint ({per_joint}: {loops}), "
        f"so its RMSE {_vector(rmse)} rad is {_vector(100 * share, 2)} % of the reference's RMS "
        f"(amplitudes {_vector(amplitude)} rad) — physics of Table 2's gains"
    )
    ensemble = result.ensembles.get("sinusoid", {}).get("pdg")
    if ensemble is not None and not ensemble.sensitive and not ensemble.diverged:
        text += ", not a numerical effect (its round-off ensemble agrees)"
    return [text + "."]


def _same_model(setup: Setup) -> bool:
    if setup.plant is setup.nominal:
        return True
    plant, nominal = setup.plant.parameters(), setup.nominal.parameters()
    return plant.keys() == nominal.keys() and all(
        math.isclose(plant[key], nominal[key], rel_tol=1e-12, abs_tol=1e-15) for key in plant
    )


def disturbance_reason(result: Reproduction) -> list[str]:
    """PD+G's steady error under a constant disturbance; what the network learns."""
    context = _pdg_context(result, "disturbance")
    step = None if context is None else context[0].disturbance
    if context is None or not isinstance(step, StepDisturbance):
        return []
    setup, pdg, kp = context
    d = np.asarray(step.amplitude, dtype=float)  # [N·m]
    onset, duration = step.time, setup.settings.duration
    if onset >= duration:
        return [_after_the_end(onset, duration)]
    out = []
    if _same_model(setup):
        steady = d / kp  # |e| = K_p⁻¹|d| with exact gravity compensation [rad]
        predicted = float(np.abs(steady).sum() * (duration**2 - onset**2) / 2.0)
        ours = pdg.metrics.index("itae")
        paper = _published(result, "disturbance", "pdg", "ITAE")
        text = (
            f"With exact gravity compensation a constant disturbance d = {_vector(d)} N·m leaves "
            f"PD+G the steady error |e| = K_p⁻¹|d| = {_vector(np.abs(steady))} rad whatever the "
            f"arm's inertia: an ITAE of ≈ Σ|e_j|·(T² − t_d²)/2 = {_g(predicted, 3)} from "
            f"t_d = {_g(onset)} s on alone; the run gives {_g(float(ours or math.nan))}"
        )
        if paper is not None:
            text += f", the paper {_g(paper)}"
            if relation(paper, predicted, FLAG_THRESHOLD) != 0 and ours is not None:
                text += ", a value Table 2's gains cannot produce with this disturbance"
        out.append(text + ".")
    learned = _usable(result, "disturbance", "pdg_rbfnn")
    if learned is not None and "tau_nn" in learned[0].result.signals:
        run = learned[0].result
        tau_nn = run.signals["tau_nn"]
        end = _end_mean(run, tau_nn)
        active = np.abs(d) > 0
        miss = np.abs(tau_nn[:, active] + d[active]) > LEARNED_FRACTION * np.abs(d[active])
        after = run.t >= onset
        late = np.flatnonzero(after & miss.any(axis=1))
        learnt_in = (
            None
            if late.size and late[-1] == run.t.shape[0] - 1
            else (float(run.t[late[-1] + 1]) - onset if late.size else 0.0)
        )
        text = (
            f"The proposed controller's network torque τ_NN ends at {_vector(end)} N·m (mean of "
            f"the last {_g(END_WINDOW)} s), "
        )
        side, paper_itae = _against_paper(result, "disturbance", learned[0])
        if learnt_in is None:
            text += f"not −d to {100 * LEARNED_FRACTION:g} % within the run"
            own = learned[0].metrics.index("itae") or math.nan
            text += f"; its ITAE {_g(own)} is {paper_itae}." if paper_itae else "."
        else:
            why = ", so " if side < 0 else "; "
            itae = f"its ITAE {_g(learned[0].metrics.index('itae') or math.nan)} is {paper_itae}"
            text += (
                f"−d to {100 * LEARNED_FRACTION:g} % within {_g(learnt_in, 2)} s of the onset: "
                "with α applied every control sample the learning law acts as an integral "
                "action" + (f"{why}{itae}." if paper_itae else ".")
            )
        out.append(text)
    return out


def _after_the_end(onset: float, duration: float) -> str:
    return (
        f"The disturbance starts at t = {_g(onset)} s, not before the run's end "
        f"({_g(duration)} s): nothing in these runs shows its effect."
    )


@dataclass(frozen=True)
class GravityRest:
    """Where PD+G comes to rest on a target with a gravity mismatch (eq. (7) at rest).

    At rest τ = K_p e + Ĝ(q) must hold the plant's G(q) at the measured q = q_d − e, so the
    steady error solves K_p e = G(q_d − e) − Ĝ(q_d − e); every moment below is evaluated at
    that q, so the printed mismatch and the quoted e agree.

    Attributes:
        target: The target q_d [rad], shape ``(n,)``.
        error: The steady error e = q_d − q [rad], shape ``(n,)``.
        plant: The plant's gravity torque G(q_d − e) [N·m], shape ``(n,)``.
        model: The controllers' model's Ĝ(q_d − e) [N·m], shape ``(n,)``.
    """

    target: np.ndarray
    error: np.ndarray
    plant: np.ndarray
    model: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """The rest position q = q_d − e [rad]."""
        return np.asarray(self.target - self.error)

    @property
    def mismatch(self) -> np.ndarray:
        """G − Ĝ at the rest position [N·m] (= K_p e)."""
        return np.asarray(self.plant - self.model)


def gravity_rest(
    plant: ArmModel, nominal: ArmModel, kp: np.ndarray, target: np.ndarray
) -> GravityRest | None:
    """PD+G's rest on ``target`` q_d [rad] with gains ``kp`` [N·m/rad]: e solving
    K_p e = G(q_d − e) − Ĝ(q_d − e) by scipy's root finder (``None`` when it finds none)."""
    from scipy.optimize import root

    target = np.asarray(target, dtype=float)

    def residual(error: np.ndarray) -> np.ndarray:
        q = target - error
        return np.asarray(kp * error - (plant.gravity(q) - nominal.gravity(q)))

    solution = root(residual, np.zeros_like(target))  # hybr: relative xtol 1.5e-8
    if not solution.success:
        return None
    error = np.asarray(solution.x, dtype=float)
    q = target - error
    return GravityRest(target, error, plant.gravity(q), nominal.gravity(q))


def mass_comparison(plant: ArmModel, nominal: ArmModel) -> str:
    """How the plant's total mass compares with the controllers' model's, from the models:
    heavier, lighter, about as heavy (within :data:`SAME_WITHIN`) or exactly as heavy."""
    ours, model = total_mass(plant), total_mass(nominal)
    against = "the model the controllers use"
    if math.isclose(ours, model, rel_tol=1e-12):
        links = [key for key in plant.parameters() if key.endswith(".mass")]
        moved = any(
            not math.isclose(plant.parameters()[key], nominal.parameters().get(key, math.nan))
            for key in links
        )
        spread = ", distributed differently over its links" if moved else ""
        return f"weighs as much as {against} ({_g(ours)} kg in all{spread})"
    side = relation(ours, model)
    amount = f"{_g(ours)} kg against {_g(model)} kg"
    if side == 0:
        return f"weighs about as much as {against} ({amount}, {_pct(ours / model - 1.0)})"
    return f"is {_side(side, 'heavier', 'lighter', '')} than {against} ({amount})"


def gravity_comparison(rest: GravityRest) -> str:
    """Per joint, the plant's gravity moment against the model's at the rest position, and
    what that makes of Ĝ: larger (Ĝ under-compensates), smaller (over-compensates), about the
    same (within :data:`SAME_WITHIN`: Ĝ about matches), or of the other sign."""
    parts = []
    for joint, (ours, model) in enumerate(zip(rest.plant, rest.model, strict=True)):
        name = f"θ{joint + 1}"
        if ours * model < 0.0:
            parts.append(f"{name} of the other sign (Ĝ pushes the wrong way)")
            continue
        side = relation(abs(ours), abs(model))
        change = abs(ours) / abs(model) - 1.0 if model != 0.0 else math.inf
        amount = f"{_g(100 * abs(change), 2)} % " if math.isfinite(change) else ""
        if side == 0:
            parts.append(f"{name} about the same ({_pct(change)}: Ĝ about matches G)")
        else:
            size = _side(side, "larger", "smaller", "")
            compensates = _side(side, "under-compensates", "over-compensates", "")
            parts.append(f"{name} {amount}{size} (Ĝ {compensates})")
    return ", ".join(parts)


def uncertainty_reason(result: Reproduction) -> list[str]:
    """The gravity mismatch PD+G leaves as a steady error, and the network removes."""
    context = _pdg_context(result, "uncertainty")
    if context is None or _same_model(context[0]):
        return []
    setup, pdg, kp = context
    run = pdg.result
    rest = gravity_rest(setup.plant, setup.nominal, kp, run.q_d[-1])
    head = f"The plant (Table 7) {mass_comparison(setup.plant, setup.nominal)}"
    if rest is None:
        return [f"{head}; no rest position of PD+G solves K_p e = G − Ĝ."]
    final = _end_mean(run, run.error)
    # How far the run's end is from the predicted rest, as a fraction of the predicted error.
    scale = max(float(np.linalg.norm(rest.error)), 1e-300)  # [rad]; e = 0 only where G = Ĝ
    off = float(np.linalg.norm(final - rest.error)) / scale
    settled = (
        f"where the prediction puts it (within {100 * SAME_WITHIN:g} %, ‖·‖)"
        if off <= SAME_WITHIN
        else f"{_g(100 * off, 2)} % (‖·‖) from the prediction"
    )
    out = [
        f"{head}; at PD+G's rest on the final target q_d = {_vector(rest.target)} rad, where "
        f"K_p e = G(q_d − e) − Ĝ(q_d − e) (eq. (4)) gives e = {_vector(rest.error)} rad, that "
        f"is at q = q_d − e = {_vector(rest.position)} rad, the plant's gravity torque "
        f"G = {_vector(rest.plant)} N·m against the model's Ĝ = {_vector(rest.model)} N·m: "
        f"{gravity_comparison(rest)}; G − Ĝ = {_vector(rest.mismatch)} N·m = K_p e.",
        f"PD+G holds that mismatch only with the steady error e = K_p⁻¹(G − Ĝ); its run ends "
        f"at {_vector(final)} rad (mean of the last {_g(END_WINDOW)} s), {settled}.",
    ]
    proposed = _usable(result, "uncertainty", "pdg_rbfnn")
    if proposed is not None:
        out.append(_proposed_against(result, "uncertainty", proposed[0], pdg, rest.error))
    return out


def _published(result: Reproduction, test: str, controller: str, quantity: str) -> float | None:
    """The value the paper prints for ``controller``'s ``quantity`` in ``test``."""
    return next(
        (
            row.paper
            for row in result.comparisons
            if row.test == test and row.controller == controller and row.quantity == quantity
        ),
        None,
    )


def _against_paper(result: Reproduction, test: str, run: ControllerRun) -> tuple[int, str]:
    """The :func:`relation` of ``run``'s ITAE to the printed one by :data:`FLAG_THRESHOLD`,
    and ``"below the printed 1.2 (0.25×)"`` (``(0, "")``: either missing)."""
    ours = run.metrics.index("itae")
    paper = _published(result, test, run.name, "ITAE")
    if ours is None or paper is None or not math.isfinite(ours):
        return 0, ""
    side = relation(ours, paper, FLAG_THRESHOLD)
    word = _side(side, "above", "below", f"within {WITHIN} of")
    return side, f"{word} the printed {_g(paper)} ({_ratio(ours, paper)})"


def _proposed_against(
    result: Reproduction,
    test: str,
    proposed: ControllerRun,
    pdg: ControllerRun,
    steady: np.ndarray,
) -> str:
    """Where the proposed controller ends against PD+G's steady error ``steady`` [rad], and
    its ITAE against PD+G's and the printed one."""
    own = proposed.result
    end = _end_mean(own, own.error)
    fraction = float(np.linalg.norm(end) / np.linalg.norm(steady))
    learned = (
        "its network has learned the mismatch"
        if fraction <= LEARNED_FRACTION
        else "its network has not removed the mismatch within the run"
    )
    text = (
        f"The proposed controller ends at {_vector(end, 2)} rad, {_g(100 * fraction, 2)} % of "
        f"PD+G's steady error (‖·‖; {100 * LEARNED_FRACTION:g} % counts as learned): {learned}"
    )
    ours, base = proposed.metrics.index("itae"), pdg.metrics.index("itae")
    if ours is None or base is None:
        return text + "."
    word = _side(relation(ours, base), "above", "below", "about")
    _, paper = _against_paper(result, test, proposed)
    printed = f" and {paper}" if paper else ""
    return f"{text}; its ITAE {_g(ours)} is {word} PD+G's ({_ratio(ours, base)}){printed}."


REASONS = {
    "step": step_reason,
    "sinusoid": sinusoid_reason,
    "disturbance": disturbance_reason,
    "uncertainty": uncertainty_reason,
}


# ---------------------------------------------------------------------------- sensitivity


def sensitivity_sentence(result: Reproduction, test: str) -> list[str]:
    """What the sensitivity study says about this test: the closest variant, and how far the
    worst-reproduced value moves across the variants."""
    rows = result.sensitivity.get(test)
    if not rows:
        return []
    fixes = [row.variant.label for row in rows if row.reproduces]
    if fixes:
        return [
            f"The sensitivity study reproduces the table under: {'; '.join(fixes)} "
            "(a hint at what the authors did, not a replacement of the result above)."
        ]
    best = closest_variant(rows)
    if best is None:
        return [f"Every one of the {len(rows)} sensitivity variants diverged."]
    text = (
        f"None of the {len(rows)} alternative readings of the paper's open choices brings "
        f"every value within {WITHIN}; the closest is “{best.variant.label}” "
        f"({best.within}/{len(best.comparisons)} within {WITHIN})"
    )
    base = [row for row in result.comparisons if row.test == test]
    flagged = [row for row in base if row.flagged and row.note is None]
    if flagged:
        worst = max(flagged, key=lambda row: abs(row.relative_difference or 0.0))
        spread = _range_over_variants(worst, rows)
        if spread:
            text += f", and {spread}"
    return [text + "."]


def _range_over_variants(worst: Comparison, rows: Sequence[SensitivityRow]) -> str:
    values: list[tuple[float, str]] = []
    for row in rows:
        if row.diverged:
            continue
        match = next(
            (
                item
                for item in row.comparisons
                if item.controller == worst.controller and item.quantity == worst.quantity
            ),
            None,
        )
        if match is not None and match.value is not None and math.isfinite(match.value):
            values.append((match.value, row.variant.label))
    if not values:
        return ""
    low, high = min(v for v, _ in values), max(v for v, _ in values)
    closest_value, closest_label = min(values, key=lambda item: abs(item[0] - worst.paper))
    parts = _UNIT.match(worst.quantity)
    name, unit = (worst.quantity, "") if parts is None else (parts.group(1), f" {parts.group(2)}")
    return (
        f"{label(worst.controller)}'s {name}, the value furthest from the paper, ranges over "
        f"{_g(low)}–{_g(high)}{unit} across the {len(values)} variants that ran (paper "
        f"{_g(worst.paper)}{unit}; nearest: “{closest_label}”, {_g(closest_value)}{unit})"
    )


# ---------------------------------------------------------------------------- round-off


def roundoff_sentence(result: Reproduction, test: str) -> list[str]:
    """Whether the test's numbers survive 1e-12 rad changes of the initial state."""
    ensembles = result.ensembles.get(test)
    if not ensembles:
        return []
    who = next(iter(ensembles.values())).who
    lost = [name for name, item in ensembles.items() if item.diverged == item.size]
    sensitive = {name: item for name, item in ensembles.items() if item.sensitive}
    steady = [
        item for name, item in ensembles.items() if name not in lost and name not in sensitive
    ]
    out = []
    if lost:
        names = " and ".join(label(name) for name in lost)
        out.append(f"Round-off: every one of {who} diverges too for {names}.")
    out += [sensitive_sentence(name, item, who) for name, item in sensitive.items()]
    if steady and not sensitive:
        largest = max(item.worst()[1].relative for item in steady)
        subject = f"{who} agree" if not lost else f"for the others, {who} agree"
        out.append(
            f"Round-off: {subject} to {_g(largest, 1)} (largest relative 5–95 % spread of an "
            "index, settling times and overshoots included): these values are reproducible "
            "to round-off."
        )
    return out


def sensitive_sentence(name: str, ensemble: RoundoffEnsemble, who: str) -> str:
    """``"sensitive to round-off"``, with the quantiles that show it and the Lyapunov
    exponent."""
    if ensemble.diverged:
        return (
            f"Round-off: {label(name)} is sensitive to round-off: of {who}, "
            f"{ensemble.diverged} diverged; its values are not reproducible."
        )
    key, spread = ensemble.worst()
    growth = (
        ""
        if ensemble.lyapunov is None
        else f"; neighbouring runs separate with a {ensemble.lyapunov.describe()}"
    )
    partly = "".join(
        f"; its {quantity_label(key)} is defined in {count} of them only"
        for key, count in ensemble.partly_defined().items()
    )
    return (
        f"Round-off: {label(name)} is **sensitive to round-off** — {who} give "
        f"{spread_text(key, spread)} of the median (more than the "
        f"{100 * SPREAD_THRESHOLD:g} % this report calls reproducible){partly}{growth}; its "
        "cells show the median and quantiles, not a single run's value."
    )


# ---------------------------------------------------------------------------- figures


def _weights_sentence(run: ControllerRun, leakage: float = 0.0) -> str | None:
    """‖W‖ at the end, and whether it is still moving (:data:`DRIFT_FRACTION`); ``leakage``
    is the run's σ of the σ-modification (0: eq. (12) as printed)."""
    result = run.result
    norm = weight_norm(result)  # [N·m]
    if norm is None or result.t.shape[0] < 10:
        return None
    tail = result.t >= result.t[-1] * 0.9
    rate = float(np.polyfit(result.t[tail], norm[tail], 1)[0])  # [N·m/s]
    # The change over a run length at this rate, against the final ‖W‖.
    moving = abs(rate) * float(result.t[-1]) > DRIFT_FRACTION * float(norm[-1])
    law = "eq. (12) has no leakage" if leakage == 0.0 else f"with leakage σ = {_g(leakage)}"
    if not moving:
        trend = "levelled off"
    elif rate > 0.0:
        trend = (
            f"still growing at {_g(rate, 2)} N·m/s over the last tenth of the run: the weights "
            f"drift ({law})"
        )
    else:
        trend = f"still falling at {_g(rate, 2)} N·m/s over the last tenth of the run ({law})"
    return f"‖W‖ reaches {_g(float(norm[-1]), 3)} N·m at t = {_g(float(result.t[-1]))} s, {trend}."


def _leakage(result: Reproduction, test: str) -> float:
    """σ of the proposed controller in ``test`` (0 when unknown: the paper's law)."""
    setup = result.setups.get(test)
    built = None if setup is None else setup.controller("pdg_rbfnn")
    return float(getattr(built, "leakage", 0.0))


def phase_delay(
    t: np.ndarray, reference: np.ndarray, response: np.ndarray, longest: float
) -> float:
    """How long ``response`` trails ``reference`` (both ``(K,)`` on the uniform times ``t``
    [s]) [s], negative when it leads: the lag of their cross-correlation's peak (scipy.signal)
    within ±``longest`` [s], half the period of a periodic reference (its delay is defined
    modulo the period)."""
    from scipy.signal import correlate

    step = float(t[1] - t[0])  # [s]
    reach = min(int(longest / step), (t.shape[0] - 1) // 4)  # [samples]
    a = np.asarray(response - response.mean())
    b = np.asarray(reference - reference.mean())
    # The response's inner part slid along the whole reference: every lag in ±reach compares
    # the same samples (a full correlation's shrinking overlap would favour short lags), and
    # they span whole periods of 2·reach samples (a part-period would tilt the peak).
    periods = max((a.shape[0] - 2 * reach) // (2 * reach), 1)
    inner = a[reach : reach + periods * 2 * reach]
    b = b[: inner.shape[0] + 2 * reach]
    correlation = correlate(b, inner, mode="valid")  # lag = reach − index [samples]
    return float((reach - int(np.argmax(correlation))) * step)


def _lag_words(result: RunResult, frequency: np.ndarray, start: float) -> str:
    """Per joint, ``"θ1 lags by 0.12 s (43°)"``, ``"leads"`` or ``"in phase"`` (within
    :data:`IN_PHASE_FRACTION` of the period), from ``start`` [s] on."""
    keep = result.t >= start
    parts = []
    for joint in range(result.q.shape[1]):
        period = 1.0 / float(frequency[joint])  # [s]
        delay = phase_delay(
            result.t[keep], result.q_d[keep, joint], result.q[keep, joint], period / 2.0
        )
        degrees = 360.0 * delay / period
        if abs(delay) <= IN_PHASE_FRACTION * period:
            parts.append(f"θ{joint + 1} in phase with it, {_g(degrees, 2)}°")
        else:
            word = "lags" if delay > 0 else "leads"
            parts.append(
                f"θ{joint + 1} {word} it by {_g(abs(delay), 2)} s, {_g(abs(degrees), 2)}°"
            )
    return "; ".join(parts)


def _window_rms(result: RunResult, window: float) -> tuple[np.ndarray, np.ndarray]:
    """RMS of ‖e‖ [rad] over consecutive windows; their start times [s]."""
    starts = np.arange(0.0, result.t[-1] - window / 2, window)
    squared = np.sum(result.error**2, axis=1)
    rms = np.array(
        [
            math.sqrt(float(squared[(result.t >= a) & (result.t < a + window)].mean()))
            for a in starts
        ]
    )
    return starts, rms


def tracking_loss(
    result: RunResult, window: float = TRACKING_WINDOW
) -> tuple[float, float, float] | None:
    """(best windowed RMS error [rad], when tracking was lost [s], the final window's RMS
    [rad]), or ``None`` when tracking was not lost: lost means the windowed RMS error rises
    above :data:`LOSS_FACTOR` × its best after the best window and never comes back."""
    starts, rms = _window_rms(result, window)
    if rms.size < 3:
        return None
    best_index = int(np.argmin(rms[1:])) + 1  # the first window is the start-up transient
    best = float(rms[best_index])
    below = np.flatnonzero(rms[best_index:] <= LOSS_FACTOR * best) + best_index
    lost_index = int(below[-1]) + 1
    if lost_index >= rms.size - 1:  # at most the last window above: not a sustained loss
        return None
    return best, float(starts[lost_index]), float(rms[-1])


def step_figure(result: Reproduction, test: str) -> list[str]:
    """Settling and overshoot per stepped joint, per controller."""
    runs = result.runs.get(test)
    setup = result.setups.get(test)
    if runs is None or setup is None or setup.step_instants is None:
        return []
    texts = []
    for joint, instant in enumerate(setup.step_instants):
        if not math.isfinite(instant):
            continue
        parts = []
        for name, run in runs.runs.items():
            if run.diverged:
                parts.append(f"{label(name)} {run.note}")
                continue
            metrics = run.metrics.joints[joint]
            settle = metrics.settling_time_s
            settling = "does not settle" if settle is None else f"settles in {_g(settle)} s"
            overshoot = metrics.overshoot_pct
            over = "" if overshoot is None else f" ({_g(overshoot, 2)} % overshoot)"
            parts.append(f"{label(name)} {settling}{over}")
        texts.append(f"θ{joint + 1} steps at t = {_g(float(instant))} s: {', '.join(parts)}")
    return ["; ".join(texts) + "."] if texts else []


def sinusoid_figure(result: Reproduction, test: str = "sinusoid") -> list[str]:
    """Who tracks the sinusoid, and whether (and when) the proposed controller loses it."""
    runs = _usable(result, test, "pdg", "pdg_rbfnn")
    if runs is None:
        return []
    pdg, proposed = runs
    _, pdg_rms = _window_rms(pdg.result, TRACKING_WINDOW)
    if pdg_rms.size < 2:  # the first window is the start-up transient: nothing after it
        return [
            f"The runs ({_g(float(pdg.result.t[-1]))} s) are too short for a windowed RMS "
            f"error after the start-up ({_g(TRACKING_WINDOW)} s windows)."
        ]
    steady = float(np.median(pdg_rms[1:]))
    loss = tracking_loss(proposed.result)
    sine = result.setups[test].reference if test in result.setups else None
    phase = (
        f" ({_lag_words(pdg.result, np.asarray(sine.frequency), TRACKING_WINDOW)})"
        if isinstance(sine, SinusoidReference)
        else ""
    )
    out = [
        f"PD+G tracks the reference{phase} with a steady windowed RMS error of {_g(steady, 3)} "
        f"rad ({_g(TRACKING_WINDOW)} s windows)."
    ]
    if loss is None:
        out.append(
            f"The proposed controller keeps tracking to the end (best windowed RMS error "
            f"{_g(float(np.min(_window_rms(proposed.result, TRACKING_WINDOW)[1][1:])), 3)} rad)."
        )
    else:
        best, lost_at, final = loss
        first = _side(relation(best, steady), "worse than", "better than", "about as well as")
        last = _side(relation(final, steady), "above", "still below", "about")
        out.append(
            f"The proposed controller first tracks {first} PD+G (windowed RMS error down "
            f"to {_g(best, 2)} rad) and then loses the reference from t ≈ {_g(lost_at, 3)} s on "
            f"(windowed RMS {_g(final, 2)} rad in the last window, {last} PD+G's)."
        )
    weights = _weights_sentence(proposed, _leakage(result, test))
    if weights:
        out.append(weights)
    return out


def disturbance_figure(result: Reproduction, test: str = "disturbance") -> list[str]:
    """Where the disturbance pushes each joint at its onset, and what that does to ITAE."""
    setup = result.setups.get(test)
    runs = result.runs.get(test)
    if setup is None or runs is None or not isinstance(setup.disturbance, StepDisturbance):
        return []
    d = np.asarray(setup.disturbance.amplitude, dtype=float)
    onset = setup.disturbance.time
    if onset >= setup.settings.duration:
        return [_after_the_end(onset, setup.settings.duration)]
    out = [f"The disturbance {_vector(d)} N·m starts at t = {_g(onset)} s (dotted line)."]
    proposed = _usable(result, test, "pdg_rbfnn")
    baseline = _usable(result, "step", "pdg_rbfnn")
    if proposed is None:
        return out
    run = proposed[0].result
    at = int(np.searchsorted(run.t, onset))
    error = run.error[min(at, run.t.shape[0] - 1)]
    toward = [j for j in range(d.shape[0]) if d[j] != 0 and np.sign(error[j]) == np.sign(d[j])]
    if not toward:
        return out
    joint = max(toward, key=lambda j: abs(error[j]))
    # e = q_d − q has the sign of the move still to make toward q_d: short of the target when
    # that is the way the target moved from the start, past it otherwise.
    start = run.q[0, joint]
    moved = float(run.q_d[min(at, run.t.shape[0] - 1), joint] - start)
    where = "still short of" if np.sign(moved) == np.sign(error[joint]) else "past"
    text = (
        f"At the onset the proposed controller's θ{joint + 1} is {where} its target "
        f"(e = {_g(float(error[joint]), 2)} rad, the sign of d): the disturbance pushes it "
        "toward the target"
    )
    if baseline is not None:
        horizon = min(float(run.t[-1]), float(baseline[0].result.t[-1]))
        with_d = _itae_until(run, joint, horizon)
        without = _itae_until(baseline[0].result, joint, horizon)
        table6 = proposed[0].metrics.index("itae")
        table4 = baseline[0].metrics.index("itae")
        lowered = relation(with_d, without)
        change = _side(lowered, "raising", "lowering", "leaving about the same")
        text += (
            f", {change} θ{joint + 1}'s ITAE over the first {_g(horizon)} s: "
            f"{_g(without, 3)} (step test) against {_g(with_d, 3)}"
        )
        if table6 is not None and table4 is not None and lowered < 0 and table6 < table4:
            text += (
                f" — which is why the proposed controller's Table 6 ITAE ({_g(table6)}, over "
                f"{_g(float(run.t[-1]))} s) is lower than its Table 4 one ({_g(table4)}, over "
                f"{_g(float(baseline[0].result.t[-1]))} s)"
            )
    return [*out, text + "."]


def _itae_until(result: RunResult, joint: int, horizon: float) -> float:
    """Joint ``joint``'s ITAE over [0, ``horizon``] s (the metrics module's integral)."""
    keep = result.t <= horizon + 1e-12
    return float(integral_indices(result.t[keep], result.error[keep])["itae"][joint])


def final_errors(result: Reproduction, test: str) -> list[str]:
    """Each controller's error at the end of the run (mean of the last second)."""
    runs = result.runs.get(test)
    if runs is None:
        return []
    parts = [
        f"{label(name)} {_vector(_end_mean(run.result, run.result.error), 2)} rad"
        for name, run in runs.runs.items()
        if not run.diverged
    ]
    if not parts:
        return []
    end = max(float(run.result.t[-1]) for run in runs.runs.values())
    return [
        f"The error at the end (mean over t = {_g(end - END_WINDOW)}–{_g(end)} s): "
        f"{', '.join(parts)}."
    ]


def uncertainty_figure(result: Reproduction, test: str = "uncertainty") -> list[str]:
    out = final_errors(result, test)
    runs = _usable(result, test, "pdg_rbfnn")
    weights = None if runs is None else _weights_sentence(runs[0], _leakage(result, test))
    return [*out, weights] if weights else out


FIGURES = {
    "step": lambda result: step_figure(result, "step"),
    "sinusoid": sinusoid_figure,
    "disturbance": disturbance_figure,
    "uncertainty": uncertainty_figure,
}


# ---------------------------------------------------------------------------- the paragraphs


def table_paragraph(result: Reproduction, test: str) -> list[str]:
    """The diagnosis under a results table: agreement, misses, likely reason, sensitivity,
    round-off."""
    rows = [row for row in result.comparisons if row.test == test]
    sentences = [agreement(rows)]
    runs = result.runs.get(test)
    diverged = {} if runs is None else runs.diverged
    if diverged:
        who = " and ".join(label(name) for name in diverged)
        when = "; ".join(f"{label(name)} {note}" for name, note in diverged.items())
        sentences.append(f"{who} diverged ({when}): no value of theirs is a result.")
    reason = REASONS.get(test)
    if reason is not None:
        sentences += reason(result)
    sentences += [text for text in sensitivity_sentence(result, test) if text]
    sentences += roundoff_sentence(result, test)
    return sentences


def figure_paragraph(result: Reproduction, test: str) -> list[str]:
    """What the test's figure shows."""
    describe = FIGURES.get(test)
    return [] if describe is None else [text for text in describe(result) if text]


def improvement_paragraph(result: Reproduction) -> list[str]:
    """Table 9 against Tables 4-8: where the improvement keeps its sign and size."""
    texts = []
    for test in dict.fromkeys(row.test for row in result.improvements):
        row = next(
            (r for r in result.improvements if r.test == test and r.quantity == "ITAE"), None
        )
        if row is None or row.note is not None or row.value is None:
            continue
        ours, paper = row.value, row.paper
        if not row.flagged:
            verdict = "agrees"
        elif (ours > 0) != (paper > 0):
            verdict = (
                "opposite sign: the proposed controller is worse than PD+G here"
                if ours < 0
                else "opposite sign: the proposed controller is better than PD+G here"
            )
        else:
            verdict = "larger than printed" if abs(ours) > abs(paper) else "smaller than printed"
        texts.append(
            f"{test} {ours:+.3g} % against {paper:+.3g} % ({row.shown_difference}, {verdict})"
        )
    if not texts:
        return []
    out = [
        "Table 9 is computed from the same runs as Tables 4-8, so it inherits their "
        f"agreement; ITAE improvement: {'; '.join(texts)}."
    ]
    sensitive = [
        row.test for row in result.improvements if row.sensitive and row.quantity == "ITAE"
    ]
    if sensitive:
        out.append(
            f"The {', '.join(sensitive)} improvement is shown as the median and 5–95 % "
            "quantiles over the round-off ensemble (each pair of neighbours started from the "
            "same q(0))."
        )
    return out
