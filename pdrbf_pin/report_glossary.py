"""What the reproduction report needs to be read without the paper, as Markdown lines.

* :func:`glossary`: each controller the tables name, with its law in one line; each index
  and quantity the tables show, with its definition and unit (for the joint aggregation the
  runs used); the report's own words (*paper*, *difference*, *ok*, *sensitive to round-off*,
  *variant*).
* :func:`parameter_tables`: the paper's Tables 1 and 7 (the arms), 2 (the gains) and 3 (the
  network) as the runs used them: read from the Pinocchio models and the built controllers of
  the setups, never typed in.
* :func:`equations`: the equations the report cites by number, written out, with one value
  of each evaluated on the models so that a reader can check it by hand.

This module sits below :mod:`pdrbf_pin.reproduction` (which imports it) and imports neither
it nor :mod:`pdrbf_pin.diagnosis`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from .controllers.pd import PDController, PDGravityController
from .controllers.rbf import RBFNNController
from .engine.disturbances import StepDisturbance
from .experiments import Setup
from .metrics import SETTLING_BAND
from .model import ArmModel
from .names import label
from .references import SinusoidReference, StepReference

#: Unit of each index per joint (and for every aggregation: sum, mean and norm keep them).
INDEX_UNITS = {"itae": "rad·s²", "ise": "rad²·s", "iae": "rad·s", "rmse": "rad"}
#: Which arm each parameter table of the paper is: (test, role in its setup) → table number.
ARM_TABLES = {("step", "nominal"): 1, ("uncertainty", "plant"): 7}


def _g(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}"


def _vector(values: Iterable[float], digits: int = 6) -> str:
    return "[" + ", ".join(_g(float(v), digits) for v in values) + "]"


def _controllers(setups: Mapping[str, Setup]) -> dict[str, tuple[object, list[str]]]:
    """Each controller name of the setups → (one built instance, the tests that ran it)."""
    out: dict[str, tuple[object, list[str]]] = {}
    for test, setup in setups.items():
        for name in setup.controller_names:
            if name not in out:
                out[name] = (setup.controller(name), [])
            out[name][1].append(test)
    return out


# ---------------------------------------------------------------------------- glossary


def controller_law(controller: object) -> str:
    """The control law of a built controller in one line, with the paper's equation numbers
    (the laws of :mod:`pdrbf_pin.controllers`; e = q_d − q, ė = q̇_d − q̇)."""
    pd = "K_p e + K_d ė"
    if isinstance(controller, RBFNNController):
        if controller.layout == "per_joint":
            network = (
                "τ_NN,j = W_jᵀ φ(x_j) with x_j = [e_j, ė_j] (one network per joint) **(10)**, "
                "φ_i(x) = exp(−‖x − c_i‖² / (2σ_i²)) **(8)**"
            )
            update = "W_j ← W_j + α (K_p e + K_d ė)_j φ(x_j)"
        else:
            network = (
                "τ_NN = Wᵀ φ(x) with x = [e; ė] (one network) **(10)**, "
                "φ_i(x) = exp(−‖x − c_i‖² / (2σ_i²)) **(8)**"
            )
            update = "W ← W + α φ(x) (K_p e + K_d ė)ᵀ"
        if controller.leakage:
            update += f" − α σ_W W (σ_W = {_g(controller.leakage)})"
        return (
            f"τ = {pd} + Ĝ(q) + τ_NN **(13)**; {network}; after each control sample's torque "
            f"{update} **(12)**, with W(0) given and α per control sample"
        )
    if isinstance(controller, PDGravityController):
        return f"τ = {pd} + Ĝ(q) **(7)**, Ĝ the gravity torque of the controller's model"
    if isinstance(controller, PDController):
        return f"τ = {pd} **(6)**"
    kind = getattr(controller, "kind", type(controller).__name__)
    return f"the toolkit's `{kind}` controller (docs/controllers.md)"


def _aggregations(setups: Mapping[str, Setup]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for test, setup in setups.items():
        out.setdefault(setup.config.aggregation, []).append(test)
    return out


def index_definitions(aggregation: str) -> dict[str, str]:
    """ITAE, ISE, IAE, RMSE under ``aggregation`` (:mod:`pdrbf_pin.metrics`), each with its
    unit; e_j(t) = q_d,j(t) − q_j(t) [rad], T the run length [s]."""
    unit = {key: f"[{value}]" for key, value in INDEX_UNITS.items()}
    if aggregation == "norm":
        return {
            "ITAE": f"∫₀ᵀ t ‖e(t)‖ dt {unit['itae']}",
            "ISE": f"∫₀ᵀ ‖e(t)‖² dt {unit['ise']}",
            "IAE": f"∫₀ᵀ ‖e(t)‖ dt {unit['iae']}",
            "RMSE": f"√(ISE / T) {unit['rmse']}",
        }
    total = "Σ_j" if aggregation == "sum" else "(1/n) Σ_j"
    return {
        "ITAE": f"{total} ∫₀ᵀ t |e_j(t)| dt {unit['itae']}",
        "ISE": f"{total} ∫₀ᵀ e_j(t)² dt {unit['ise']}",
        "IAE": f"{total} ∫₀ᵀ |e_j(t)| dt {unit['iae']}",
        "RMSE": f"√(ISE / T) {unit['rmse']}",
    }


def glossary(
    setups: Mapping[str, Setup],
    *,
    flag_threshold: float,
    zero_tolerance: float,
    points_tolerance: float,
    spread_threshold: float,
) -> list[str]:
    """The report's glossary: controllers, indices and quantities, the report's own terms.

    Args:
        setups: Test → the setup it ran (the controllers, aggregation and run lengths shown).
        flag_threshold: Relative difference beyond which a value is flagged (fraction).
        zero_tolerance: Absolute tolerance of published values near zero (their unit).
        points_tolerance: Tolerance of Table 9's improvements [percentage points].
        spread_threshold: Relative 5–95 % spread (of the median) beyond which a run is
            called sensitive to round-off.
    """
    lines = ["## Glossary", "", "**Controllers** (as the tables name them):", ""]
    for name, (controller, tests) in _controllers(setups).items():
        lines.append(
            f"- **{label(name)}** (`{name}` in the experiment files; {', '.join(tests)}): "
            f"{controller_law(controller)}."
        )
    lines += [
        "",
        "Symbols: q, q̇ the joint angles [rad] and rates [rad/s] (θ_j = q_j is joint j's "
        "angle); q_d the reference; e = q_d − q [rad], ė = q̇_d − q̇ [rad/s]; K_p "
        "[N·m/rad] and K_d [N·m·s/rad] diagonal gains; τ the controller's torque [N·m]; W "
        "the network's weights [N·m], ‖W‖ their Frobenius norm; c_i, σ_i the centres and "
        "widths of the Gaussians; α the adaptation gain; D(q), C(q, q̇), G(q), B the arm's "
        "inertia, Coriolis, gravity and damping terms of eq. (1), Ĝ the gravity torque of the "
        "controllers' model; d = τ_d the disturbance torque [N·m], t_d its onset [s]; f a "
        "sinusoid's frequency [Hz]; ω_n a joint loop's natural frequency [rad/s]. Values: "
        "*Parameters used* below.",
        "",
        "**Indices and quantities** (integrals by the trapezoidal rule on the control samples):",
        "",
    ]
    lengths = ", ".join(
        f"{test} {_g(setup.settings.duration)} s" for test, setup in setups.items()
    )
    for aggregation, tests in _aggregations(setups).items():
        scope = "" if len(_aggregations(setups)) == 1 else f" ({', '.join(tests)})"
        how = {"sum": "summed over the joints", "mean": "averaged over the joints"}.get(
            aggregation, "of the error vector's norm"
        )
        for index, definition in index_definitions(aggregation).items():
            # RMSE is computed from the aggregated ISE, not aggregated itself.
            tail = "" if index == "RMSE" else f", {how}"
            lines.append(f"- **{index}**{scope} = {definition}{tail}.")
    band = f"{100 * SETTLING_BAND:g} %"
    lines += [
        f"- T: the run length ({lengths}).",
        f"- **settling time** [s] of θ_j: from joint j's step instant s_j to the first time "
        f"after which |q_j − r_j| stays within {band} of the step amplitude |A_j| (r_j the "
        "step's target) until the next step of any joint or the end of the run.",
        "- **overshoot** [%] of θ_j: 100 · max(0, max over the same window of (q_j − r_j) · "
        "sign(A_j)) / |A_j|, a percentage of the step amplitude.",
        "- **improvement** [%] (Table 9): 100 · (PD+G's index − PD+G+RBFNN's index) / PD+G's "
        "index, of the same test; positive: the proposed controller has the smaller index.",
        "",
        "**The report's words:**",
        "",
        "- *paper*: the value the paper prints (`pdrbf_pin/paper.py`); *reproduced*: computed "
        "here from the runs.",
        f"- *difference*: (reproduced − paper) / |paper| in %; for a published percentage "
        f"near zero (5 % of it under {zero_tolerance:g} pp: |paper| < "
        f"{zero_tolerance / flag_threshold:g} %) or a published 0, reproduced − paper in "
        "its own unit (pp: percentage points, the difference of two percentages); in Table "
        "9, always reproduced − paper in pp.",
        f"- *ok* (*within {100 * flag_threshold:g} %*): the value agrees with the paper: a "
        f"relative difference within ±{100 * flag_threshold:g} %, an absolute one within "
        f"±{zero_tolerance:g} (pp for percentages), a Table 9 difference within "
        f"±{points_tolerance:g} pp; **≠** otherwise, or where the run diverged.",
        "- *diverged*: the run stopped (|q̇| beyond its bound): its values are not a result.",
        "- *round-off ensemble*: the same run from initial angles moved by a tiny seeded "
        "offset; *reproducible to round-off*: every index's 5–95 % spread over that ensemble "
        f"is within {100 * spread_threshold:g} % of its median; *sensitive to round-off* "
        "otherwise (its values shown as median (5–95 %: quantiles; median in a 95 % "
        "interval)); *finite-time Lyapunov exponent* [1/s]: the rate at which neighbouring "
        "runs separate, ln‖δx‖ ∝ λt.",
        "- *open choice*: something the paper leaves unsaid (e.g. the step amplitudes); "
        "*variant*: one alternative reading of an open choice, run in the sensitivity study "
        "to see whether it brings a table closer. A variant is a diagnosis, never the result.",
        "",
    ]
    return lines


# ---------------------------------------------------------------------------- parameters


def arm_parameters(arm: ArmModel) -> dict[str, list[float]]:
    """The paper's per-joint arm parameters of ``arm``, read from its Pinocchio model.

    Symbol → one value per joint: M [kg] link mass; L [m] joint-to-next-joint length (the
    last: to the end-effector frame); d [m] joint-to-centre-of-mass distance; I [kg·m²]
    inertia about the centre of mass around the joint axis; b [N·m·s/rad] viscous damping.
    """
    model = arm.model
    data = model.createData()
    q = pin.neutral(model)
    ends = [model.jointPlacements[j + 1].translation for j in range(1, model.njoints - 1)]
    tool = model.frames[model.getFrameId(arm.end_effector)]
    ends.append(tool.placement.translation)
    axes = []
    for joint in range(1, model.njoints):
        jacobian = pin.computeJointJacobian(model, data, q, joint)  # in the joint's frame
        axes.append(np.asarray(jacobian[3:, model.joints[joint].idx_v]))
    inertias = [model.inertias[j] for j in range(1, model.njoints)]
    return {
        "M": [float(inertia.mass) for inertia in inertias],
        "L": [float(np.linalg.norm(end)) for end in ends],
        "d": [float(np.linalg.norm(inertia.lever)) for inertia in inertias],
        "I": [
            float(axis @ np.asarray(inertia.inertia) @ axis)
            for axis, inertia in zip(axes, inertias, strict=True)
        ],
        "b": [float(value) for value in arm.damping],
    }


def total_mass(arm: ArmModel) -> float:
    """Σ of the moving bodies' masses [kg]."""
    return float(sum(arm.model.inertias[j].mass for j in range(1, arm.model.njoints)))


_ARM_ROWS = (
    ("M", "link mass", "kg"),
    ("L", "link length (joint to next joint or tool)", "m"),
    ("d", "joint to the link's centre of mass", "m"),
    ("I", "link inertia about its centre of mass (joint axis)", "kg·m²"),
    ("b", "joint viscous damping", "N·m·s/rad"),
)


def _arms(setups: Mapping[str, Setup]) -> list[tuple[str, ArmModel]]:
    """The distinct arms of the setups, each with a heading: its table number (where the
    paper has one), its file, and which tests use it as plant or as the controllers' model."""
    found: dict[str, tuple[ArmModel, dict[str, list[str]], int | None]] = {}
    for test, setup in setups.items():
        for role, arm in (("plant", setup.plant), ("nominal", setup.nominal)):
            key = str(arm.source.urdf)
            entry = found.setdefault(key, (arm, {"plant": [], "nominal": []}, None))
            if test not in entry[1][role]:
                entry[1][role].append(test)
            table = ARM_TABLES.get((test, role))
            if table is not None:
                found[key] = (entry[0], entry[1], table)
    out = []
    for arm, roles, table in found.values():
        uses = []
        if roles["nominal"]:
            uses.append(f"controllers' model in {', '.join(roles['nominal'])}")
        if roles["plant"]:
            uses.append(f"plant in {', '.join(roles['plant'])}")
        title = f"Table {table}: " if table is not None else ""
        out.append((f"{title}`{arm.source.urdf.name}` ({'; '.join(uses)})", arm))
    return out


def _same(values: Sequence[object]) -> bool:
    return all(repr(value) == repr(values[0]) for value in values)


def parameter_tables(setups: Mapping[str, Setup]) -> list[str]:
    """The arms, gains and network parameters the runs used, as Markdown tables."""
    arms = _arms(setups)
    lines = [
        "## Parameters used",
        "",
        "Read from the models and controllers of the runs (the experiment files and URDFs), "
        "not from the paper. The arms (the paper's Tables 1 and 7); j = 1 … n numbers the "
        "joints from the base:",
        "",
        "| symbol | meaning | unit | " + " | ".join(heading for heading, _ in arms) + " |",
        "|---|---|---|" + "---:|" * len(arms),
    ]
    values = [arm_parameters(arm) for _, arm in arms]
    n = len(values[0]["M"]) if values else 0
    for symbol, meaning, unit in _ARM_ROWS:
        for joint in range(n):
            cells = " | ".join(
                _g(item[symbol][joint]) if joint < len(item[symbol]) else "–" for item in values
            )
            lines.append(f"| {symbol}{joint + 1} | {meaning} | {unit} | {cells} |")
    gravity = " | ".join(_g(float(np.linalg.norm(arm.model.gravity.linear))) for _, arm in arms)
    masses = " | ".join(_g(total_mass(arm)) for _, arm in arms)
    lines += [
        f"| g | gravity | m/s² | {gravity} |",
        f"| ΣM | total moving mass | kg | {masses} |",
        "",
        *_gain_tables(setups),
    ]
    return lines


def _gain_tables(setups: Mapping[str, Setup]) -> list[str]:
    """Table 2 (K_p, K_d) and Table 3 (the network) per controller, for the tests that ran
    it (one row where all tests share the values)."""
    gains: list[str] = []
    network: list[str] = []
    for name, (_, tests) in _controllers(setups).items():
        built = [setups[test].controller(name) for test in tests]
        groups = [tests] if _same([_gain_key(item) for item in built]) else [[t] for t in tests]
        for group in groups:
            controller = setups[group[0]].controller(name)
            where = ", ".join(group)
            if isinstance(controller, PDController):
                gains.append(
                    f"| {label(name)} | {where} | {_vector(controller.kp)} | "
                    f"{_vector(controller.kd)} |"
                )
            if isinstance(controller, RBFNNController):
                centres = np.asarray(controller.centres)
                shown = centres[0].T if controller.layout == "per_joint" else centres.T
                weights = np.unique(controller.initial_weights)
                initial = _g(float(weights[0])) if weights.size == 1 else "per weight"
                scale = np.unique(controller.error_scale)
                error_scale = _g(float(scale[0])) if scale.size == 1 else "per joint"
                network.append(
                    f"| {label(name)} | {where} | `{controller.layout}` | "
                    f"{controller.neurons} | "
                    f"{'; '.join(_vector(row) for row in shown)} | "
                    f"{_vector(np.unique(controller.widths))} | {_g(controller.alpha)} | "
                    f"{initial} | {error_scale} |"
                )
    out: list[str] = []
    if gains:
        out += [
            "The gains (the paper's Table 2):",
            "",
            "| controller | tests | K_p [N·m/rad] | K_d [N·m·s/rad] |",
            "|---|---|---|---|",
            *gains,
            "",
        ]
    if network:
        out += [
            "The network (the paper's Table 3); centres: the rows of c for e [rad] and ė "
            "[rad/s], one column per neuron (joint 1's network where each joint has one); α "
            "per control sample; inputs divided by the error scale:",
            "",
            "| controller | tests | layout | neurons | centres c | widths σ | α | W(0) [N·m] | "
            "error scale |",
            "|---|---|---|---:|---|---|---:|---:|---:|",
            *network,
            "",
        ]
    return out


def _gain_key(controller: object) -> object:
    """What the gain tables show of ``controller`` (equal keys: one row for those tests)."""
    if not isinstance(controller, PDController):
        return None
    key: list[object] = [controller.kp.tolist(), controller.kd.tolist()]
    if isinstance(controller, RBFNNController):
        key += [
            controller.layout,
            controller.alpha,
            np.asarray(controller.centres).tolist(),
            np.asarray(controller.widths).tolist(),
            np.asarray(controller.initial_weights).tolist(),
            np.asarray(controller.error_scale).tolist(),
        ]
    return key


# ---------------------------------------------------------------------------- equations


def _arm_of(setups: Mapping[str, Setup], test: str, role: str) -> ArmModel | None:
    setup = setups.get(test)
    if setup is None:
        return None
    return setup.plant if role == "plant" else setup.nominal


def equations(setups: Mapping[str, Setup]) -> list[str]:
    """The equations the report cites by number, written out; each with one value computed
    from the models, for a check by hand."""
    lines = [
        "## Equations cited",
        "",
        "The paper's numbering; D, C, G, B are computed by Pinocchio from the URDFs (the "
        "two-link forms below are what it computes for these arms, except where noted).",
        "",
        "- **(1)** the arm: D(q) q̈ + C(q, q̇) q̇ + B q̇ + G(q) = τ + τ_d, with τ_d the "
        "disturbance torque (the simulated form; the variant *disturbance sign* uses τ − τ_d).",
    ]
    nominal = _arm_of(setups, "step", "nominal")
    if nominal is not None and nominal.n == 2:
        p = arm_parameters(nominal)
        m1, m2 = p["M"]
        l1 = p["L"][0]
        d1, d2 = p["d"]
        i1, i2 = p["I"]
        q0 = np.zeros(2)
        printed = m1 * d1**2 + i1 + m2 * (l1**2 + d2**2 + 2 * l1 * d2)
        d11 = float(nominal.mass_matrix(q0)[0, 0])
        lines.append(
            "- **(2)** the inertia matrix: D11 = M1 d1² + I1 + M2 (L1² + d2² + 2 L1 d2 cos θ2) "
            "+ I2, D12 = D21 = M2 (d2² + L1 d2 cos θ2) + I2, D22 = M2 d2² + I2. The paper "
            "prints D11 without + I2, which rigid-body dynamics requires (link 2 turns at "
            "θ̇1 + θ̇2); the runs use the rigid-body D11, the variant *printed eq. (2)* the "
            f"printed one. Check (Table 1, θ = 0): printed D11 = {_g(printed)} kg·m², "
            f"Pinocchio's D11 = {_g(d11)} kg·m² (the difference I2 = {_g(i2)} kg·m²)."
        )
        g = float(np.linalg.norm(nominal.model.gravity.linear))
        gravity = nominal.gravity(q0)
        lines.append(
            "- **(4)** the gravity torque: G1 = g (M1 d1 + M2 L1) cos θ1 + g M2 d2 cos(θ1 + θ2), "
            "G2 = g M2 d2 cos(θ1 + θ2); θ = 0 is horizontal and positive angles lift the arm. "
            f"Check (Table 1, θ = 0): g (M1 d1 + M2 L1) + g M2 d2 = "
            f"{_g(g * (m1 * d1 + m2 * l1) + g * m2 * d2)} N·m, Pinocchio's G1 = "
            f"{_g(float(gravity[0]))} N·m."
        )
    lines.append(
        "- **(12)** the learning law: W ← W + α · (K_p e + K_d ė) · φ(x), once per control "
        "sample, after the torque; no leakage term, so nothing pulls W back (see the "
        "*Glossary* for the laws it belongs to)."
    )
    sine = setups.get("sinusoid")
    if sine is not None and isinstance(sine.reference, SinusoidReference):
        ref = sine.reference
        parts = [
            f"θ{j + 1}d(t) = {_g(float(ref.offset[j])) + ' + ' if ref.offset[j] else ''}"
            f"{_g(float(ref.amplitude[j]))} sin(2π · {_g(float(ref.frequency[j]))} t"
            f"{' + ' + _g(float(ref.phase[j])) if ref.phase[j] else ''}) [rad]"
            for j in range(ref.amplitude.shape[0])
        ]
        lines.append(
            f"- **(41)-(42)** the sinusoid test's reference, as the file gives it: "
            f"{'; '.join(parts)} (t in s, phases in rad)."
        )
    lines.append("")
    return lines


# ---------------------------------------------------------------------------- the tests


def tests_table(setups: Mapping[str, Setup], tables: Mapping[str, int]) -> list[str]:
    """One row per test: its table, run length, reference, disturbance and arms."""
    lines = [
        "The four tests as run (from their experiment files):",
        "",
        "| test | table | T [s] | control period [ms] | reference | disturbance τ_d | plant | "
        "controllers' model |",
        "|---|---:|---:|---:|---|---|---|---|",
    ]
    for test, setup in setups.items():
        ref = setup.reference
        if isinstance(ref, StepReference):
            reference = (
                f"steps of {_vector(ref.amplitude)} rad at t = {_vector(ref.step_time)} s "
                f"from {_vector(ref.initial)} rad"
            )
        elif isinstance(ref, SinusoidReference):
            reference = "sinusoid, eqs. (41)-(42)"
        else:
            reference = type(ref).__name__
        disturbance = setup.disturbance
        if disturbance is None:
            dist = "none"
        elif isinstance(disturbance, StepDisturbance):
            dist = f"{_vector(disturbance.amplitude)} N·m from t = {_g(disturbance.time)} s"
        else:
            dist = disturbance.describe()
        lines.append(
            f"| {test} | {tables.get(test, '–')} | {_g(setup.settings.duration)} | "
            f"{_g(1e3 * setup.settings.control_period)} | {reference} | {dist} | "
            f"`{setup.plant.source.urdf.name}` | `{setup.nominal.source.urdf.name}` |"
        )
    return [*lines, ""]
