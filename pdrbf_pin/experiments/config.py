"""Experiment files: parse, validate, override, and build once into a :class:`Setup`.

An experiment file is TOML. Its stable, scriptable contract::

    name = "step"                 # results go to results/<name> by default
    duration = 15.0               # [s]
    control_period = 0.001        # [s]   (optional; also plant_step, integrator, max_speed,
                                  #        delay_samples, aggregation)
    [plant]                       # the "real" arm: urdf = PATH (relative to this file)
    urdf = "../../urdf/arm2dof.urdf"     # or robot = "ur5" (example-robot-data)
    [nominal]                     # what the controllers believe
    urdf = "../../urdf/arm2dof.urdf"
    [initial]                     # optional; default at rest at q = 0
    q = [0.0, 0.0]
    [reference]                   # kind = "step" | "sinusoid" | "waypoints" | "csv" |
                                  #        "cartesian"
    kind = "step"
    amplitude = [0.5, 0.3]        # [rad], one per joint
    step_time = [0.0, 5.0]        # [s]
    [disturbance]                 # optional; kind = "none" | "step" | "sinusoid" | "spring"
    kind = "step"                 # (or several [[disturbance]] tables: their torques add)
    time = 8.0
    amplitude = [3.0, 3.0]        # [N·m]
    [controllers.pdg]             # one table per controller; the key is its name in output,
    kp = [49.8072, 18.4379]       # its kind is `type` (default: the key): pd, pdg, pdg_rbfnn
    kd = [16.0914, 19.6671]
    [provenance]                  # free notes carried into the report (strings, numbers)

Overrides (``--set a.b=VALUE``) take VALUE as TOML (``[0.5, 0.3]``, ``1e-3``, ``"text"``); a
bare word that is not TOML is taken as a string (``--set plant.robot=ur5``). Paths given in
the file are relative to the file; paths given with ``--set`` are relative to the working
directory.

Each controller's table (its fields, units and defaults) is defined next to the controller in
:mod:`pdrbf_pin.controllers` and found through :mod:`~pdrbf_pin.controllers.registry` by its
``type``. :meth:`Experiment.build` resolves a validated experiment once into a :class:`Setup`
(models, reference, settings, disturbance, initial state, controller factory) that every
command takes.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializeAsAny,
    ValidationError,
    field_validator,
    model_validator,
)

from .. import integrators
from ..controllers import Controller, registry
from ..controllers.custom import resolve_class_path, resolve_table_paths
from ..controllers.registry import BuildContext, ControllerSettings
from ..digests import check_digest
from ..errors import ConfigError, MissingFileError, PdrbfError
from ..events import Event, EventRange, PayloadEvent, SetEvent, plant_phases
from ..field_meta import about
from ..model import ArmModel
from ..names import label
from ..references import Reference, SinusoidReference, StepReference
from ..sensing import Sensing, Sensors
from ..simulation import (
    Actuators,
    Disturbance,
    Disturbances,
    SimulationSettings,
    SinusoidDisturbance,
    SpringDisturbance,
    StepDisturbance,
    field_defaults,
    resolve_plant_step,
)
from ..trajectories import (
    cartesian_reference,
    read_samples,
    sample_reference,
    waypoint_reference,
)
from ..urdf_tools import Perturbation
from ._messages import did_you_mean, explain

#: The engine's defaults (one copy, in pdrbf_pin.engine.settings and pdrbf_pin.sensing): the
#: schema below takes them.
_SETTINGS = field_defaults(SimulationSettings)
_ACTUATORS = field_defaults(Actuators)
_SENSING = field_defaults(Sensing)

if TYPE_CHECKING:
    IntegratorName = str
else:  # the choices of the registry (pdrbf_pin.integrators), generated
    IntegratorName = Literal[integrators.NAMES]

Number = float | int
Vector = list[float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class ModelSourceConfig(_Strict):
    """Exactly one of ``urdf`` (path) or ``robot`` (example-robot-data name), optionally
    perturbed on load: ``set`` / ``scale`` tables as in perturbation spec files, e.g. an
    unknown payload ``set = {ee_link = {mass = 2.0}}`` on the plant only."""

    urdf: Annotated[str | None, about("a URDF file (relative to the experiment file)")] = None
    robot: Annotated[
        str | None, about("an example-robot-data arm (`pdrbf robots` lists them)")
    ] = None
    set: Annotated[
        dict[str, dict[str, float]] | None,
        about(
            "values set on load, ELEMENT = {PARAM = VALUE} as in perturbation spec files",
            unit="the parameter's own (kg, m, kg·m², N·m·s/rad, N·m)",
        ),
    ] = None
    scale: Annotated[
        dict[str, dict[str, float]] | None,
        about("factors applied on load, ELEMENT = {PARAM = FACTOR}", unit="dimensionless"),
    ] = None
    lock: Annotated[
        list[str] | None, about("joints held at q = 0 (besides a named robot's grippers)")
    ] = None
    sha256: Annotated[
        str | None,
        about(
            "the urdf file's SHA-256 (hex), as a results directory records it: other content is "
            "refused"
        ),
    ] = None
    package_dirs: Annotated[
        list[str] | None,
        about(
            "folders that resolve the urdf's package:// meshes, for the viewer (relative to the "
            "experiment file); default: the urdf's folder"
        ),
    ] = None

    @model_validator(mode="after")
    def _exactly_one(self) -> ModelSourceConfig:
        if (self.urdf is None) == (self.robot is None):
            raise ValueError("give exactly one of urdf or robot")
        return self

    def load(self) -> ArmModel:
        if self.urdf is not None:
            check_digest(self.urdf, self.sha256, field="sha256")
        arm = ArmModel.load(
            urdf=self.urdf,
            robot=self.robot,
            locked_joints=self.lock or (),
            package_dirs=self.package_dirs or (),
        )
        if not (self.set or self.scale):
            return arm
        return perturbed_arm(arm, Perturbation.from_tables(self.set, self.scale))

    def key(self) -> str:
        """Identity of the model this loads (equal keys load equal models)."""
        return self.model_dump_json()


def perturbed_arm(arm: ArmModel, perturbation: Perturbation) -> ArmModel:
    """``arm`` with ``perturbation`` (values set and scales) applied, in memory.

    The plant is a copy of ``arm``'s Pinocchio model with the new inertias, joint placements,
    damping and friction (:meth:`ArmModel.perturbed`), validated as physical; no file is
    written, so the plant always reflects the current source.
    """
    return arm.perturbed(perturbation.resolve(arm.parameters()))


class InitialConfig(_Strict):
    q: Annotated[
        Vector | None, about("initial joint positions, one per joint (default: zeros)", unit="rad")
    ] = None
    v: Annotated[
        Vector | None,
        about("initial joint velocities, one per joint (default: zeros)", unit="rad/s"),
    ] = None


PerJoint = Vector | float  # a number applies to every joint


class StepReferenceConfig(_Strict):
    kind: Literal["step"]
    amplitude: Annotated[PerJoint, about("step heights", unit="rad")]
    step_time: Annotated[
        PerJoint, about("step instants (a step at t = 0 is on from the start)", unit="s")
    ]
    initial: Annotated[
        PerJoint | None, about("value before the step (default: 0)", unit="rad")
    ] = None


class SinusoidReferenceConfig(_Strict):
    kind: Literal["sinusoid"]
    amplitude: Annotated[
        PerJoint, about("q_d = offset + amplitude·sin(2π·frequency·t + phase)", unit="rad")
    ]
    frequency: Annotated[PerJoint, about("per joint", unit="Hz")]
    phase: Annotated[PerJoint | None, about("per joint (default: 0)", unit="rad")] = None
    phase_per_joint: Annotated[float, about("added to joint j's phase j times", unit="rad")] = 0.0
    offset: Annotated[
        PerJoint | Literal["initial"] | None, about('"initial": around initial.q', unit="rad")
    ] = None


class WaypointsReferenceConfig(_Strict):
    """Joint waypoints; q_d holds the first waypoint before its time and the last after."""

    kind: Literal["waypoints"]
    times: Annotated[Vector, about("the waypoints' instants, strictly increasing", unit="s")]
    positions: Annotated[list[Vector], about("one row per time, one value per joint", unit="rad")]
    velocities: Annotated[
        list[Vector] | None,
        about(
            'for "quintic": one row per time (default: at rest at every waypoint)', unit="rad/s"
        ),
    ] = None
    interpolation: Annotated[
        Literal["quintic", "cubic-spline"],
        about(
            '"quintic": per segment the quintic through the positions and velocities with zero '
            'accelerations at the waypoints (jtraj per segment); "cubic-spline": one cubic '
            "spline through every waypoint"
        ),
    ] = "quintic"
    boundary: Annotated[
        Literal["clamped", "natural", "not-a-knot"],
        about(
            'the cubic spline\'s end conditions: "clamped" zero velocities, "natural" zero '
            'accelerations, "not-a-knot" a continuous third derivative at the second and '
            "last-but-one waypoints"
        ),
    ] = "clamped"


class CsvReferenceConfig(_Strict):
    """Samples in a CSV file: a header row naming the columns `t`, `q1`..`qn` (or the joint
    names) and optionally `qd1`..`qdn`, `qdd1`..`qddn`, a unit in brackets allowed (`t [s]`,
    `q1 [deg]`, `qd1 [deg/s]`); then one row per instant, times strictly increasing. With
    velocities, a Hermite spline through the file's derivatives; positions only, a cubic
    spline (`smoothing` = 0) or a smoothing spline. Held before the first and after the last
    row."""

    kind: Literal["csv"]
    file: Annotated[str, about("the CSV file (relative to the experiment file)")]
    units: Annotated[
        Literal["rad", "deg"], about("the angles' unit where the header gives none")
    ] = "rad"
    smoothing: Annotated[
        float,
        about(
            "positions only: 0 interpolates every sample; λ > 0 a cubic smoothing spline "
            "minimising Σ residual² + λ ∫ q̈² dt",
            unit="s³",
        ),
    ] = 0.0
    boundary: Annotated[
        Literal["clamped", "natural", "not-a-knot"],
        about("the interpolating spline's end conditions (as for waypoints)"),
    ] = "not-a-knot"
    sha256: Annotated[
        str | None, about("the file's SHA-256 (hex), as a results directory records it")
    ] = None


class CartesianReferenceConfig(_Strict):
    """An end-effector path made a joint reference by the nominal model's kinematics:
    straight lines between the waypoints travelled with minimum jerk, damped-least-squares
    IK every `ik_step` (from `initial.q`), clamped to the joint limits, splined."""

    kind: Literal["cartesian"]
    frame: Annotated[str, about("a frame of the nominal model (a link or joint name)")]
    times: Annotated[Vector, about("the waypoints' instants, strictly increasing", unit="s")]
    positions: Annotated[
        list[Vector], about("the frame origin's waypoints in the world frame, [x, y, z]", unit="m")
    ]
    orientations: Annotated[
        list[Vector] | None,
        about(
            "the frame's orientation at each waypoint, [roll, pitch, yaw] as in URDF "
            "(R = Rz·Ry·Rx); default: position only",
            unit="rad",
        ),
    ] = None
    tolerance: Annotated[
        float, about("a waypoint farther than this from its IK solution is an error", unit="m")
    ] = 1e-3
    orientation_tolerance: Annotated[float, about("the same for the orientation", unit="rad")] = (
        1e-3
    )
    ik_step: Annotated[float, about("the largest time between IK samples", unit="s")] = 0.01
    damping: Annotated[float, about("λ of the damped least squares (J Jᵀ + λ² I)", unit="m")] = (
        1e-2
    )


class NoDisturbanceConfig(_Strict):
    kind: Literal["none"] = "none"


class StepDisturbanceConfig(_Strict):
    kind: Literal["step"]
    time: Annotated[float, about("onset: the torque is added from this instant on", unit="s")]
    amplitude: Annotated[Vector, about("torque added at each joint", unit="N·m")]


class SinusoidDisturbanceConfig(_Strict):
    kind: Literal["sinusoid"]
    amplitude: Annotated[
        Vector, about("τ_dist = amplitude·sin(2π·frequency·t + phase)", unit="N·m")
    ]
    frequency: Annotated[float, about(unit="Hz")]
    phase: Annotated[float, about(unit="rad")] = 0.0


class SpringDisturbanceConfig(_Strict):
    kind: Literal["spring"]
    frame: Annotated[
        str, about("the plant frame (link, joint or URDF frame name) whose origin is pulled")
    ]
    stiffness: Annotated[
        Vector | float,
        about(
            "K per world axis, one number or three (x, y, z): F = K·(p₀ − p) − D·ṗ, "
            "τ = JᵀF at every integrator stage",
            unit="N/m",
        ),
    ]
    damping: Annotated[
        Vector | float, about("D per world axis, one number or three", unit="N·s/m")
    ] = 0.0
    anchor: Annotated[
        Vector | None,
        about(
            "p₀, the world point pulled toward (default: the frame's position at initial.q)",
            unit="m",
        ),
    ] = None
    start: Annotated[
        float, about("acts on the plant sub-steps that start at or after this", unit="s")
    ] = 0.0
    stop: Annotated[
        float | None, about("and before this (default: the end of the run)", unit="s")
    ] = None


DisturbanceTable = Annotated[
    NoDisturbanceConfig
    | StepDisturbanceConfig
    | SinusoidDisturbanceConfig
    | SpringDisturbanceConfig,
    Field(discriminator="kind"),
]


class ActuatorsConfig(_Strict):
    """``[actuators]``: what the plant's joints do beyond the rigid-body dynamics."""

    saturation: Annotated[bool, about("clip the applied torque to the effort limits")] = (
        _ACTUATORS["saturation"]
    )
    effort_limit: Annotated[
        Vector | float | None, about("default: the URDF's <limit effort>", unit="N·m")
    ] = None
    friction: Annotated[
        bool, about("the URDF's <dynamics friction> f [N·m] as f·tanh(q̇ / v_s)")
    ] = _ACTUATORS["friction"]
    friction_velocity: Annotated[float, about("v_s", unit="rad/s")] = _ACTUATORS[
        "friction_velocity"
    ]


class SensingConfig(_Strict):
    """``[sensing]``: what the controller measures (default: the true state)."""

    position_noise: Annotated[Vector | float, about("σ_q, Gaussian, per sample", unit="rad")] = (
        _SENSING["position_noise"]
    )
    velocity_noise: Annotated[
        Vector | float, about("σ_q̇ of a measured velocity", unit="rad/s")
    ] = _SENSING["velocity_noise"]
    counts_per_revolution: Annotated[
        int | None, about("encoder resolution", unit="counts/rev")
    ] = _SENSING["counts_per_revolution"]
    velocity: Annotated[
        Literal["measured", "difference", "filtered", "alpha-beta", "kalman"],
        about(
            "q̇ from a velocity sensor, or estimated from the measured position: its backward "
            "difference, a second-order filtered derivative, an α-β filter or a steady-state "
            "Kalman filter"
        ),
    ] = _SENSING["velocity"]
    cutoff_hz: Annotated[
        float | None,
        about(
            "f_c: `difference`: an optional first-order low-pass; `filtered`: the cut-off of "
            "s·ω²/(s² + 2ζωs + ω²), ω = 2π·f_c (required, below 1/(2·control_period))",
            unit="Hz",
        ),
    ] = _SENSING["cutoff_hz"]
    damping: Annotated[
        float | None,
        about("ζ of `filtered` (default 1/√2, Butterworth)", unit="dimensionless"),
    ] = _SENSING["damping"]
    alpha: Annotated[
        float | None,
        about("α of `alpha-beta` (required; stable for 0 < α < 2)", unit="dimensionless"),
    ] = _SENSING["alpha"]
    beta: Annotated[
        float | None,
        about("β of `alpha-beta` (required; stable for 0 < β < 4 - 2α)", unit="dimensionless"),
    ] = _SENSING["beta"]
    acceleration_noise: Annotated[
        Vector | float | None,
        about(
            "σ_a of `kalman`'s constant-velocity model (required): its gains weigh it against "
            "σ_q² + Δ²/12 (Δ: the encoder's step)",
            unit="rad/s²",
        ),
    ] = _SENSING["acceleration_noise"]
    seed: Annotated[
        int,
        about(
            "noise seed (run b of a sweep: child b of SeedSequence(seed))", unit="dimensionless"
        ),
    ] = _SENSING["seed"]


class PayloadEventConfig(_Strict):
    """A payload picked up by the plant (the controllers' nominal model is not told): its
    inertia is added to the body that carries ``frame`` from ``time`` on, and taken off
    again at ``release``. An event acts from the first control instant at or after its
    time."""

    kind: Literal["payload"]
    time: Annotated[float, about("when it is picked up", unit="s")]
    frame: Annotated[str, about("the plant frame it is attached to (a link's name, say)")]
    mass: Annotated[float, about("its mass (> 0)", unit="kg")]
    com: Annotated[
        Vector | None, about("its centre of mass in the frame (default: the origin)", unit="m")
    ] = None
    inertia: Annotated[
        Vector | None,
        about(
            "about its centre of mass, in the frame's axes: [ixx, iyy, izz] or [ixx, ixy, ixz, "
            "iyy, iyz, izz] (default: zero, a point mass)",
            unit="kg·m²",
        ),
    ] = None
    release: Annotated[
        float | None, about("when it is let go (after time; default: held to the end)", unit="s")
    ] = None

    def event(self) -> PayloadEvent:
        inertia = list(self.inertia or [0.0] * 6)
        if len(inertia) == 3:  # principal moments along the frame's axes
            inertia = [inertia[0], 0.0, 0.0, inertia[1], 0.0, inertia[2]]
        elif len(inertia) != 6:
            raise ConfigError(
                f"expected 3 or 6 numbers, got {len(inertia)}: {inertia}", field="inertia"
            )
        com = list(self.com or [0.0] * 3)
        if len(com) != 3:
            raise ConfigError(f"expected 3 numbers (x, y, z), got {com}", field="com")
        return PayloadEvent(
            self.time, self.frame, self.mass, tuple(com), tuple(inertia), self.release
        )


class SetEventConfig(_Strict):
    """Plant parameters changed from ``time`` on (the nominal model is not told), with the
    plant's ``set`` / ``scale`` syntax: ``set = {joint2 = {damping = 0.4}}``, ``scale =
    {joint2 = {damping = 2.0}}`` (a factor on the value at that time)."""

    kind: Literal["set"]
    time: Annotated[float, about("when the change happens", unit="s")]
    set: Annotated[
        dict[str, dict[str, float]] | None,
        about(
            "values set, ELEMENT = {PARAM = VALUE}",
            unit="the parameter's own (kg, m, kg·m², N·m·s/rad, N·m)",
        ),
    ] = None
    scale: Annotated[
        dict[str, dict[str, float]] | None,
        about("factors applied, ELEMENT = {PARAM = FACTOR}", unit="dimensionless"),
    ] = None

    def event(self) -> SetEvent:
        return SetEvent.from_tables(self.time, self.set, self.scale)


#: What a drawn plant varies besides the perturbation fraction: the keys of
#: ``[montecarlo]`` and of a benchmark study's ``[benchmark]`` (:mod:`pdrbf_pin.study`).
PerturbOnly = Annotated[
    list[str] | None,
    about(
        "perturb only the parameters matching one of these globs (`*.mass`, `link2.*`, "
        "`joint2.damping`; default: all)"
    ),
]
VaryRanges = Annotated[
    dict[str, list[float]] | None,
    about(
        "event parameters drawn uniformly per plant, KEY = [LOW, HIGH]: events.I.mass, "
        "events.I.set.ELEMENT.PARAM, events.I.scale.ELEMENT.PARAM",
        unit="the parameter's own (kg, N·m·s/rad, a factor)",
    ),
]


class MonteCarloConfig(_Strict):
    """What ``sweep montecarlo`` and ``tune --robust`` draw for each plant, besides the
    ``--perturb`` fraction: ``--perturb-only`` replaces ``perturb_only``, ``--vary`` adds to
    ``vary`` (the same key: replaced)."""

    perturb_only: PerturbOnly = None
    vary: VaryRanges = None

    def ranges(self) -> tuple[EventRange, ...]:
        out = []
        for key, bounds in (self.vary or {}).items():
            if len(bounds) != 2:
                raise ConfigError(f"expected [LOW, HIGH], got {bounds}", field=f"vary.{key}")
            out.append(EventRange(key, float(bounds[0]), float(bounds[1])))
        return tuple(out)


class ExperimentConfig(_Strict):
    """A validated experiment (see the module docstring for the file format)."""

    name: Annotated[str, about("results go to `results/NAME` by default")]
    title: Annotated[str, about("shown in reports, summaries and figure titles")] = ""
    description: Annotated[str, about("free text for the results directory's README")] = ""
    duration: Annotated[float, about("length of the run", unit="s")]
    control_period: Annotated[
        float,
        about(
            "T_c: the controllers' sample period (their torque is held between samples)", unit="s"
        ),
    ] = _SETTINGS["control_period"]
    # None (from Python; TOML has no null) means the control period.
    plant_step: Annotated[
        float | Literal["auto"] | None,
        about(
            '`"auto"`: the largest T_c/m whose h·λ stays within half the integrator\'s stability '
            "bound (λ: the arm's stiffest joint); a number: that step, refused if unstable",
            unit="s",
        ),
    ] = _SETTINGS["plant_step"]
    integrator: Annotated[IntegratorName, about("the plant's integrator")] = _SETTINGS[
        "integrator"
    ]
    max_speed: Annotated[
        float, about("a run whose |q̇| exceeds this stops as diverged", unit="rad/s")
    ] = _SETTINGS["max_speed"]
    delay_samples: Annotated[
        int,
        about(
            "sensor-to-actuator delay: the controllers see the state this many periods late",
            unit="control periods",
        ),
    ] = _SETTINGS["delay_samples"]
    aggregation: Annotated[
        Literal["sum", "mean", "norm"],
        about(
            "how the per-joint indices are combined into the aggregate ones (sum, mean, or "
            "Euclidean norm over the joints)"
        ),
    ] = "sum"
    plant: Annotated[ModelSourceConfig, about("the “real” arm that is integrated")]
    nominal: Annotated[ModelSourceConfig, about("the model the controllers believe")]
    initial: Annotated[InitialConfig, about("the initial state (default: at rest at q = 0)")] = (
        InitialConfig()
    )
    actuators: Annotated[
        ActuatorsConfig, about("saturation and friction of the plant's joints")
    ] = ActuatorsConfig()
    sensing: Annotated[
        SensingConfig, about("what the controllers measure (default: the true state)")
    ] = SensingConfig()
    reference: Annotated[
        StepReferenceConfig
        | SinusoidReferenceConfig
        | WaypointsReferenceConfig
        | CsvReferenceConfig
        | CartesianReferenceConfig,
        Field(discriminator="kind"),
        about("the desired trajectory"),
    ]
    disturbance: Annotated[
        DisturbanceTable | list[DisturbanceTable],
        about(
            "a torque added at the plant's joints, or several (`[[disturbance]]` tables: "
            "their torques add)"
        ),
    ] = NoDisturbanceConfig()
    events: Annotated[
        list[Annotated[PayloadEventConfig | SetEventConfig, Field(discriminator="kind")]] | None,
        about("what happens to the plant during the run, one [[events]] table each"),
    ] = None
    montecarlo: Annotated[
        MonteCarloConfig | None, about("what a Monte Carlo sweep or robust tuning draws")
    ] = None
    # Tables validated by the registry's discriminated union on ``type`` (built-ins and any
    # type registered with :func:`pdrbf_pin.controllers.registry.register`).
    controllers: Annotated[
        dict[str, SerializeAsAny[ControllerSettings]],
        about("one table per controller; its key is its name in every output"),
    ]
    provenance: Annotated[
        dict[str, str | float | int | list[float] | list[str]],
        about("free notes carried into the report (strings, numbers, lists)"),
    ] = Field(default_factory=dict)

    @field_validator("controllers", mode="before")
    @classmethod
    def _controller_tables(cls, value: Any) -> Any:
        return registry.validate_configs(value)

    @model_validator(mode="after")
    def _some_controller(self) -> ExperimentConfig:
        if not self.controllers:
            raise ValueError("list at least one [controllers.NAME] table")
        return self


def _format_validation_error(
    exc: ValidationError, source: str | Path | None, raw: Mapping[str, Any] | None = None
) -> ConfigError:
    """One pydantic error as one plain line naming the key, what was expected, and the
    closest valid key or choice for a typo (see :mod:`._messages`)."""
    return explain(exc, ExperimentConfig, raw, source)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The table of the TOML file at ``path`` (an experiment or a benchmark study).

    Raises:
        MissingFileError: no such file.
        ConfigError: a folder, or malformed TOML (naming the file).
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise MissingFileError("file not found", source=path) from exc
    except IsADirectoryError as exc:
        raise ConfigError("is a directory, expected a TOML file", source=path) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML ({exc})", source=path) from exc


def parse_value(text: str) -> Any:
    """An override's value: TOML if it parses, else the text itself (a bare string)."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(raw: dict[str, Any], assignment: str) -> None:
    """Apply ``a.b.c=VALUE`` to the raw experiment table, in place."""
    key, sep, text = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(
            f"expected KEY=VALUE, got {assignment!r}", field="overrides", value=assignment
        )
    parts = key.split(".")
    node: Any = raw
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list):  # an array of tables: events.0.time
            if not all(isinstance(item, dict) for item in node):
                raise ConfigError(
                    f"{'.'.join(parts[:depth])} is a value, not a table",
                    field=key,
                    value=assignment,
                )
            if not (part.isdigit() and int(part) < len(node)):
                raise ConfigError(
                    f"{'.'.join(parts[:depth])} has {len(node)} table"
                    f"{'' if len(node) == 1 else 's'}: expected an index from 0, got {part!r}",
                    field=key,
                    value=assignment,
                )
            node = node[int(part)]
            continue
        child = node.setdefault(part, {})
        if not isinstance(child, dict) and not (
            isinstance(child, list) and depth < len(parts) - 2
        ):
            raise ConfigError(
                f"{'.'.join(parts[: depth + 1])} is a value, not a table",
                field=key,
                value=assignment,
            )
        node = child
    value = parse_value(text.strip())
    if parts[-1] == "urdf" and isinstance(value, str):
        value = str(Path(value).resolve())
    if parts == ["reference", "file"] and isinstance(value, str):
        value = str(Path(value).resolve())
        node.pop("sha256", None)
    if parts[-1] == "package_dirs" and isinstance(value, list):
        value = [str(Path(item).resolve()) if isinstance(item, str) else item for item in value]
    if parts[0] == "controllers" and parts[-1] == "class":  # a custom class's file
        value = resolve_class_path(value, Path.cwd())
    node[parts[-1]] = value
    if parts[:1] in (["plant"], ["nominal"]) and parts[-1] in ("urdf", "robot"):
        # Choosing one source replaces the other, and the digest recorded for the old one.
        node.pop("robot" if parts[-1] == "urdf" else "urdf", None)
        node.pop("sha256", None)
    if parts[0] == "controllers" and parts[-1] == "class":
        node.pop("sha256", None)


def _resolve_paths(raw: dict[str, Any], base: Path) -> None:
    for section in ("plant", "nominal"):
        table = raw.get(section)
        if isinstance(table, dict) and isinstance(table.get("urdf"), str):
            table["urdf"] = str((base / table["urdf"]).resolve())
        if isinstance(table, dict) and isinstance(table.get("package_dirs"), list):
            table["package_dirs"] = [
                str((base / item).resolve()) if isinstance(item, str) else item
                for item in table["package_dirs"]
            ]
    reference = raw.get("reference")
    if isinstance(reference, dict) and isinstance(reference.get("file"), str):
        reference["file"] = str((base / reference["file"]).resolve())
    resolve_table_paths(raw.get("controllers"), base)  # custom classes' files


def _tag_controllers(raw: dict[str, Any]) -> None:
    controllers = raw.get("controllers")
    if isinstance(controllers, dict):
        for name, table in controllers.items():
            if isinstance(table, dict):
                table.setdefault("type", name)
                types = registry.names()
                if table["type"] not in types:
                    kind = table["type"]
                    raise ConfigError(
                        f"unknown controller type {kind!r}{did_you_mean(kind, types)}; "
                        f"expected one of {', '.join(types)}",
                        field=f"controllers.{name}.type",
                        value=kind,
                    )


@dataclass(frozen=True)
class Experiment:
    """A validated experiment and where it came from.

    Attributes:
        config: The validated content.
        source: The file it was read from (``None`` when built in code).
        overrides: The ``--set`` assignments applied on top of the file.
    """

    config: ExperimentConfig
    source: Path | None = None
    overrides: tuple[str, ...] = ()

    @classmethod
    def from_dict(
        cls,
        raw: Mapping[str, Any],
        *,
        source: Path | None = None,
        overrides: Sequence[str] = (),
        base: Path | None = None,
    ) -> Experiment:
        table = copy.deepcopy(dict(raw))
        if base is not None:
            _resolve_paths(table, base)
        try:
            for assignment in overrides:
                apply_override(table, assignment)
            _tag_controllers(table)
            config = ExperimentConfig.model_validate(table)
        except ValidationError as exc:
            raise _format_validation_error(exc, source, table) from exc
        except ConfigError as exc:
            raise ConfigError(
                exc.message, source=source, field=exc.field, value=exc.value
            ) from exc
        return cls(config, source, tuple(overrides))

    @classmethod
    def load(cls, path: str | Path, overrides: Sequence[str] = ()) -> Experiment:
        """Read, resolve paths, apply ``overrides`` and validate an experiment file."""
        path = Path(path)
        raw = read_toml(path)
        return cls.from_dict(raw, source=path, overrides=overrides, base=path.parent)

    def with_overrides(self, overrides: Sequence[str]) -> Experiment:
        """A copy with more ``--set`` assignments applied (paths relative to the cwd)."""
        changed = Experiment.from_dict(self.to_dict(), source=self.source, overrides=overrides)
        return replace(changed, overrides=(*self.overrides, *overrides))

    def with_controllers(self, names: Sequence[str], *, field: str = "controllers") -> Experiment:
        """A copy that runs only the controllers ``names`` (in that order).

        Raises:
            ConfigError: no name, a repeated name, or one the experiment does not have
                (named, with the closest one; ``field``: the option or key to blame).
        """
        raw = self.to_dict()
        known = list(raw["controllers"])
        if not names:
            raise ConfigError(f"expected one or more of {', '.join(known)}", field=field)
        for name in names:
            if name not in raw["controllers"]:
                raise ConfigError(
                    f"no controller {name!r}{did_you_mean(name, known)}; the experiment has "
                    f"{', '.join(known)}",
                    source=self.source,
                    field=field,
                    value=name,
                )
        if len(set(names)) != len(names):
            raise ConfigError(f"a controller is named twice in {list(names)}", field=field)
        raw["controllers"] = {name: raw["controllers"][name] for name in names}
        return replace(self, config=ExperimentConfig.model_validate(raw))

    def to_dict(self) -> dict[str, Any]:
        return self.config.model_dump(mode="json", exclude_none=True)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    @property
    def name(self) -> str:
        return self.config.name

    def labels(self) -> dict[str, str]:
        """The display name of each controller, by key: its table's ``label``, else the
        built-in name of its key (:func:`pdrbf_pin.names.label`), else the key."""
        return {
            key: table.label if table.label is not None else label(key)
            for key, table in self.config.controllers.items()
        }

    # -- building the objects ---------------------------------------------------------------

    def settings(self) -> SimulationSettings:
        c = self.config
        return _wrap(
            self.source,
            "",
            lambda: SimulationSettings(
                duration=c.duration,
                control_period=c.control_period,
                plant_step=c.plant_step,
                integrator=c.integrator,
                max_speed=c.max_speed,
                delay_samples=c.delay_samples,
            ),
        )

    def models(self, cache: dict[str, ArmModel] | None = None) -> tuple[ArmModel, ArmModel]:
        """(plant, nominal), each loaded once: equal sources share one model.

        Args:
            cache: Models already loaded, by :meth:`ModelSourceConfig.key`; filled as
                models are loaded (so that derived setups reuse them).
        """
        cache = {} if cache is None else cache
        loaded = []
        for prefix, source in (("plant", self.config.plant), ("nominal", self.config.nominal)):
            key = source.key()
            if key not in cache:
                cache[key] = _wrap(self.source, prefix, source.load)
            loaded.append(cache[key])
        plant, nominal = loaded
        if plant.n != nominal.n:
            described = [
                f"robot {c.robot!r}" if c.robot is not None else f"urdf {c.urdf!r}"
                for c in (self.config.plant, self.config.nominal)
            ]
            raise ConfigError(
                f"the plant ({described[0]}) has {plant.n} joints but the nominal model "
                f"({described[1]}) has {nominal.n}: the controller's model must be of the same "
                "arm: set nominal.robot (or nominal.urdf) to the plant's too",
                source=self.source,
                field="nominal",
            )
        return plant, nominal

    def reference(self, n: int | None = None, model: ArmModel | None = None) -> Reference:
        """The reference for an ``n``-joint arm (numbers in the file apply to every joint);
        ``model``: the nominal model, which a Cartesian path needs (its kinematics) and
        which names a file's joint columns."""
        r = self.config.reference
        if isinstance(r, WaypointsReferenceConfig | CsvReferenceConfig | CartesianReferenceConfig):
            return _wrap(self.source, "", lambda: self._data_reference(r, n, model))
        if n is None:
            lengths = [len(v) for v in r.model_dump().values() if isinstance(v, list)]
            if not lengths:
                raise ConfigError(
                    "every reference field is a number: the joint count comes from the arm",
                    source=self.source,
                    field="reference",
                )
            n = lengths[0]

        def per_joint(value: Any) -> Any:
            return [float(value)] * n if isinstance(value, int | float) else value

        for key, value in r.model_dump().items():  # the field whose count is off, by name
            if isinstance(value, list) and len(value) != n:
                raise ConfigError(
                    f"expected {n} values (one per joint), got {len(value)}: {value}",
                    source=self.source,
                    field=f"reference.{key}",
                )

        if isinstance(r, StepReferenceConfig):
            return _wrap(
                self.source,
                "",
                lambda: StepReference.create(
                    per_joint(r.amplitude), per_joint(r.step_time), per_joint(r.initial)
                ),
            )
        phase = np.asarray(per_joint(r.phase if r.phase is not None else 0.0), dtype=float)
        if phase.shape == (n,):
            phase = phase + r.phase_per_joint * np.arange(n)
        offset = r.offset
        if offset == "initial":
            offset = self.config.initial.q if self.config.initial.q is not None else 0.0
        return _wrap(
            self.source,
            "",
            lambda: SinusoidReference.create(
                per_joint(r.amplitude), per_joint(r.frequency), phase, per_joint(offset)
            ),
        )

    def _data_reference(
        self,
        r: WaypointsReferenceConfig | CsvReferenceConfig | CartesianReferenceConfig,
        n: int | None,
        model: ArmModel | None,
    ) -> Reference:
        """A reference of the kinds made from data (:mod:`pdrbf_pin.trajectories`)."""
        if isinstance(r, WaypointsReferenceConfig):
            joints = n if n is not None else (len(r.positions[0]) if r.positions else 0)
            return waypoint_reference(
                r.times,
                r.positions,
                joints,
                velocities=r.velocities,
                interpolation=r.interpolation,
                boundary=r.boundary,
            )
        if model is None:
            raise ConfigError(
                f"a {r.kind} reference needs the arm's model (its joints, its kinematics)",
                field="reference",
            )
        if isinstance(r, CsvReferenceConfig):
            check_digest(r.file, r.sha256, field="reference.sha256")
            samples = _wrap(
                self.source,
                "reference.file",
                lambda: read_samples(r.file, model.joint_names, r.units),
            )
            return sample_reference(samples, smoothing=r.smoothing, boundary=r.boundary)
        q0, _ = self.initial_state(model.n)
        return cartesian_reference(
            model,
            r.frame,
            r.times,
            r.positions,
            orientations=r.orientations,
            q_start=q0,
            ik_step=r.ik_step,
            tolerance=r.tolerance,
            orientation_tolerance=r.orientation_tolerance,
            damping=r.damping,
        )

    def events(self, plant: ArmModel) -> tuple[Event, ...]:
        """The ``[[events]]`` tables, each checked against ``plant`` (its frames, its
        parameters), and all of them together (a ``set`` on a ``set``)."""
        events: list[Event] = []
        for index, table in enumerate(self.config.events or ()):
            event = _wrap(self.source, f"events.{index}", table.event)
            _wrap(self.source, f"events.{index}", lambda event=event: plant_phases(plant, [event]))
            events.append(event)
        if len(events) > 1:
            _wrap(self.source, "events", lambda: plant_phases(plant, events))
        return tuple(events)

    def disturbance(self) -> Disturbance | None:
        """The ``[disturbance]`` table, or the sum of the ``[[disturbance]]`` tables (one
        table of a list: that one), or ``None``."""
        parts = [part for _, part in self._disturbances()]
        if not parts:
            return None
        return parts[0] if len(parts) == 1 else Disturbances(tuple(parts))

    def _disturbances(self) -> list[tuple[str, Disturbance]]:
        """Each disturbance of the file (kind "none" left out) with its key prefix
        (``disturbance``, or ``disturbance[i]`` in a list)."""
        d = self.config.disturbance
        tables = [("disturbance", d)] if not isinstance(d, list) else [
            (f"disturbance[{i}]", table) for i, table in enumerate(d)
        ]  # fmt: skip
        parts = []
        for prefix, table in tables:
            part = _wrap_part(self.source, prefix, lambda table=table: _disturbance(table))
            if part is not None:
                parts.append((prefix, part))
        return parts

    def controller(self, name: str, nominal: ArmModel) -> Controller:
        """Controller ``name``, built on the nominal model (defaults from it where unset).

        Prefer :meth:`build` then :meth:`Setup.controller`, which resolve the rest once.
        """
        self._controller_config(name)
        q0, _ = self.initial_state(nominal.n)
        return self._controller(name, nominal, self._context(nominal, q0))

    def _context(self, nominal: ArmModel, q0: np.ndarray | None) -> BuildContext:
        return BuildContext(
            q0=np.zeros(nominal.n) if q0 is None else q0,
            reference=self.reference(nominal.n, nominal),
            times=np.linspace(0.0, self.config.duration, DEFAULT_SAMPLES),
            control_period=self.config.control_period,
        )

    def _controller_config(self, name: str) -> ControllerSettings:
        if name not in self.config.controllers:
            raise ConfigError(
                f"no controller {name!r}; the file has {', '.join(self.config.controllers)}",
                source=self.source,
                field="controllers",
            )
        return self.config.controllers[name]

    def _controller(self, name: str, nominal: ArmModel, context: BuildContext) -> Controller:
        config = self._controller_config(name)
        return _wrap(
            self.source,
            f"controllers.{name}",
            lambda: registry.build(config, nominal, context),
        )

    def initial_state(self, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        init = self.config.initial
        for key, values in (("q", init.q), ("v", init.v)):
            if values is not None and len(values) != n:
                raise ConfigError(
                    f"expected {n} values (one per joint), got {values}",
                    source=self.source,
                    field=f"initial.{key}",
                )
        return (
            None if init.q is None else np.array(init.q),
            None if init.v is None else np.array(init.v),
        )

    def build(self, *, models: dict[str, ArmModel] | None = None) -> Setup:
        """Resolve and check everything once: the :class:`Setup` every command runs on.

        Bad input fails here, before any run or write, with one line naming the file, key
        and value. Each distinct model is loaded once (plant and nominal share one when
        their sources are equal); every controller is built once to validate its table.

        Args:
            models: Models already loaded (see :meth:`models`), e.g. by another setup.
        """
        cache = {} if models is None else models
        settings = self.settings()
        plant, nominal = self.models(cache)
        reference = self.reference(plant.n, nominal)  # checks each per-joint field's count
        disturbance = self.disturbance()
        for prefix, part in self._disturbances():
            _wrap_part(self.source, prefix, lambda part=part: part.sample(np.zeros(1), plant.n))
            for spring in part.springs:
                _wrap_part(self.source, prefix, lambda spring=spring: spring.frame_id(plant))
        springs = () if disturbance is None else disturbance.springs
        q0, v0 = self.initial_state(plant.n)
        context = BuildContext(
            q0=np.zeros(plant.n) if q0 is None else q0,
            reference=reference,
            times=np.linspace(0.0, self.config.duration, DEFAULT_SAMPLES),
            control_period=self.config.control_period,
        )
        for name in self.config.controllers:
            self._controller(name, nominal, context)
        steps = reference.step_instants() if isinstance(reference, StepReference) else None
        actuators, sensing = self.actuators(plant.n), self.sensing()
        if sensing is not None:  # the per-joint values and the estimator at this period
            period = self.config.control_period
            _wrap(self.source, "", lambda: Sensors(sensing, 1, plant.n, period))
        events = self.events(plant)
        phases = plant_phases(plant, events)  # the plant step must suit every phase
        settings, step_note = _wrap(
            self.source,
            "",
            lambda: resolve_plant_step(
                phases, settings, self.config.plant_step, actuators, context.q0, springs
            ),
        )
        return Setup(
            experiment=self,
            plant=plant,
            nominal=nominal,
            reference=reference,
            settings=settings,
            disturbance=disturbance,
            q0=q0,
            v0=v0,
            step_instants=steps,
            context=context,
            actuators=actuators,
            sensing=sensing,
            step_note=step_note,
            model_cache=cache,
            file_reference=reference,
            events=events,
        )

    def actuators(self, n: int) -> Actuators:
        """The ``[actuators]`` table for an ``n``-joint arm."""
        a = self.config.actuators
        limit = a.effort_limit
        if isinstance(limit, int | float):
            limit = [float(limit)] * n
        return _wrap(
            self.source,
            "actuators",
            lambda: Actuators(
                saturation=a.saturation,
                effort_limit=None if limit is None else tuple(limit),
                friction=a.friction,
                friction_velocity=a.friction_velocity,
            ),
        )

    def sensing(self) -> Sensing | None:
        """The ``[sensing]`` table, or ``None`` for ideal sensors."""
        c = self.config.sensing
        sensing = _wrap(
            self.source,
            "",
            lambda: Sensing(
                position_noise=_numbers(c.position_noise),
                velocity_noise=_numbers(c.velocity_noise),
                counts_per_revolution=c.counts_per_revolution,
                velocity=c.velocity,
                cutoff_hz=c.cutoff_hz,
                damping=c.damping,
                alpha=c.alpha,
                beta=c.beta,
                acceleration_noise=(
                    None if c.acceleration_noise is None else _numbers(c.acceleration_noise)
                ),
                seed=c.seed,
            ),
        )
        return None if sensing.ideal else sensing

    def check(self) -> Setup:
        """Build everything once (see :meth:`build`), so bad input fails before any run."""
        return self.build()


def step_amplitudes(config: ExperimentConfig) -> np.ndarray:
    """A step reference's amplitudes [rad], ``(n,)`` or ``(1,)`` (one for every joint).

    Raises:
        ConfigError: the reference is not a step.
    """
    reference = config.reference
    if not isinstance(reference, StepReferenceConfig):
        raise ConfigError(
            f"expected a step reference, got kind {reference.kind!r}", field="reference.kind"
        )
    return np.atleast_1d(np.asarray(reference.amplitude, dtype=float))


def _numbers(value: float | list[float]) -> float | tuple[float, ...]:
    return float(value) if isinstance(value, int | float) else tuple(value)


def _disturbance(table: BaseModel) -> Disturbance | None:
    """The disturbance of one ``[disturbance]`` table (``None`` for kind "none")."""
    if isinstance(table, StepDisturbanceConfig):
        return StepDisturbance(table.time, tuple(table.amplitude))
    if isinstance(table, SinusoidDisturbanceConfig):
        return SinusoidDisturbance(tuple(table.amplitude), table.frequency, table.phase)
    if isinstance(table, SpringDisturbanceConfig):
        return SpringDisturbance(
            table.frame,
            _numbers(table.stiffness),
            _numbers(table.damping),
            None if table.anchor is None else tuple(table.anchor),
            table.start,
            table.stop,
        )
    return None


#: Reference samples over the run used by defaults that look at the reference.
DEFAULT_SAMPLES = 2001


@dataclass(frozen=True, eq=False)
class Setup:
    """An experiment resolved once: what runs, sweeps, tuning, checks and the viewer take.

    Built by :meth:`Experiment.build`, which validated every part. Controllers are stateful,
    so :meth:`controller` makes a fresh one per run from the validated table.

    Attributes:
        experiment: The validated experiment it was built from.
        plant: The "real" arm that is integrated.
        nominal: The model the controllers believe (the same object as ``plant`` when both
            come from the same source).
        reference: The desired trajectory, one entry per joint.
        settings: Simulation settings (duration, periods, integrator, delay).
        disturbance: Added joint torque, or ``None``.
        q0, v0: Initial state [rad], [rad/s], or ``None`` (at rest at q = 0) as the file says.
        step_instants: Per joint, the instant [s] of its step (step references), else None.
        context: The q0 / reference / times that controller defaults are computed from.
        actuators: Saturation and friction (``[actuators]``).
        sensing: What the controllers measure (``[sensing]``), ``None``: the true state.
        step_note: Which plant step is used and why (``plant_step = "auto"`` or given).
        model_cache: Models loaded so far by source; derived setups reuse them.
        file_reference: The reference the experiment file describes (``reference`` is
            another object when a Python reference replaced it: :meth:`with_reference`).
        events: What happens to the plant during the run (``[[events]]``, checked against
            it; :mod:`pdrbf_pin.events`).
    """

    experiment: Experiment
    plant: ArmModel
    nominal: ArmModel
    reference: Reference
    settings: SimulationSettings
    disturbance: Disturbance | None
    q0: np.ndarray | None
    v0: np.ndarray | None
    step_instants: np.ndarray | None
    context: BuildContext
    actuators: Actuators = field(default_factory=Actuators)
    sensing: Sensing | None = None
    step_note: str = ""
    model_cache: dict[str, ArmModel] = field(default_factory=dict, repr=False)
    file_reference: Reference | None = field(default=None, repr=False)

    @property
    def python_reference(self) -> bool:
        """Whether the reference is not the file's (a Python one replaced it): a results
        directory then records it by its samples, never as the file's kind."""
        return self.reference is not self.file_reference

    def with_reference(self, reference: Reference) -> Setup:
        """This setup tracking ``reference`` (e.g. a
        :class:`~pdrbf_pin.references.FunctionReference`) instead of the file's; controller
        defaults that look at the reference see it too."""
        if reference.n != self.plant.n:
            raise ConfigError(
                f"the reference has {reference.n} joints, the arm {self.plant.n}",
                field="reference",
            )
        return replace(
            self, reference=reference, context=replace(self.context, reference=reference)
        )

    events: tuple[Event, ...] = ()

    @property
    def config(self) -> ExperimentConfig:
        return self.experiment.config

    @property
    def name(self) -> str:
        return self.experiment.name

    @property
    def source(self) -> Path | None:
        return self.experiment.source

    @property
    def controller_names(self) -> tuple[str, ...]:
        """The controllers of the file, in its order."""
        return tuple(self.config.controllers)

    def controller(self, name: str) -> Controller:
        """A fresh controller ``name`` (its own state), from the validated table."""
        return self.experiment._controller(name, self.nominal, self.context)

    def with_overrides(self, overrides: Sequence[str]) -> Setup:
        """The setup of ``experiment.with_overrides(overrides)``, reusing loaded models (and
        tracking this setup's Python reference, if it has one)."""
        built = self.experiment.with_overrides(overrides).build(models=self.model_cache)
        return built.with_reference(self.reference) if self.python_reference else built

    def with_controllers(self, names: Sequence[str], *, field: str = "controllers") -> Setup:
        """This setup running only the controllers ``names`` (in that order; the errors of
        :meth:`Experiment.with_controllers`)."""
        return replace(self, experiment=self.experiment.with_controllers(names, field=field))


def as_setup(item: Experiment | Setup) -> Setup:
    """``item`` if it is a setup, else ``item.build()``."""
    return item if isinstance(item, Setup) else item.build()


def _wrap(source: Path | None, prefix: str, build: Any) -> Any:
    """Run ``build`` and re-raise a toolkit error with the experiment file and key prefix."""
    try:
        return build()
    except PdrbfError as exc:
        # The original error stays the cause (``__cause__``); a missing file stays one.
        error = MissingFileError if isinstance(exc, FileNotFoundError) else ConfigError
        if exc.source is not None and exc.source != str(source):
            # An error in another file (a URDF): keep its own one-line text, say where from.
            raise error(str(exc), source=source, field=prefix or None, value=exc.value) from exc
        field = ".".join(part for part in (prefix, exc.field or "") if part) or None
        raise error(exc.message, source=source, field=field, value=exc.value) from exc


def _wrap_part(source: Path | None, prefix: str, build: Any) -> Any:
    """:func:`_wrap` for one disturbance table: the engine names its keys ``disturbance.KEY``,
    which in a list of tables is ``disturbance[i].KEY`` (``prefix``)."""

    def renamed() -> Any:
        try:
            return build()
        except PdrbfError as exc:
            if exc.field is not None and exc.field.split(".")[0] == "disturbance":
                exc.field = prefix + exc.field.removeprefix("disturbance")
            raise

    return _wrap(source, "", renamed)
