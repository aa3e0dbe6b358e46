"""Experiment files: parse, validate, override, run, save.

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
    [reference]                   # kind = "step" | "sinusoid"
    kind = "step"
    amplitude = [0.5, 0.3]        # [rad], one per joint
    step_time = [0.0, 5.0]        # [s]
    [disturbance]                 # optional; kind = "none" | "step"
    kind = "step"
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
"""

from __future__ import annotations

import copy
import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ._io import atomic_directory, atomic_write_text
from .controllers import (
    CONTROLLER_KINDS,
    ComputedTorqueController,
    Controller,
    FilteredRBFController,
    default_joint_gains,
)
from .controllers.pd import PDController, PDGravityController
from .controllers.rbf import PAPER_ALPHA, PAPER_CENTRES, RBFNNController
from .errors import ConfigError, PdrbfError, ResultsError
from .metrics import Metrics, compute_metrics
from .model import ArmModel
from .references import Reference, SinusoidReference, StepReference
from .simulation import (
    Disturbance,
    SimulationResult,
    SimulationSettings,
    SinusoidDisturbance,
    StepDisturbance,
    simulate,
)
from .urdf_tools import Perturbation, perturb_urdf

Number = float | int
Vector = list[float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class ModelSourceConfig(_Strict):
    """Exactly one of ``urdf`` (path) or ``robot`` (example-robot-data name), optionally
    perturbed on load: ``set`` / ``scale`` tables as in perturbation spec files, e.g. an
    unknown payload ``set = {ee_link = {mass = 2.0}}`` on the plant only."""

    urdf: str | None = None
    robot: str | None = None
    set: dict[str, dict[str, float]] | None = None
    scale: dict[str, dict[str, float]] | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> ModelSourceConfig:
        if (self.urdf is None) == (self.robot is None):
            raise ValueError("give exactly one of urdf or robot")
        return self

    def load(self) -> ArmModel:
        arm = ArmModel.load(urdf=self.urdf, robot=self.robot)
        if not (self.set or self.scale):
            return arm
        return perturbed_arm(arm, Perturbation.from_tables(self.set, self.scale))


def perturbed_arm(arm: ArmModel, perturbation: Perturbation) -> ArmModel:
    """``arm`` with ``perturbation`` applied, through a URDF cached by content in the temp dir.

    The cached file keeps the source's mesh paths; the arm keeps its package dirs, locked
    joints and end effector.
    """
    import hashlib
    import tempfile

    key = json.dumps(
        [str(arm.source.urdf), dict(perturbation.values), dict(perturbation.scales)],
        sort_keys=True,
    )
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    cache = Path(tempfile.gettempdir()) / "pdrbf-perturbed"
    target = cache / f"{arm.source.urdf.stem}-{digest}.urdf"
    if not target.is_file():
        perturb_urdf(arm.source.urdf, target, perturbation, note="perturbed on load")
    return ArmModel.from_urdf(
        target,
        locked_joints=arm.source.locked_joints,
        package_dirs=arm.source.package_dirs,
        end_effector=arm.end_effector,
        robot=f"{arm.name} (perturbed)",
    )


class InitialConfig(_Strict):
    q: Vector | None = None  # [rad]
    v: Vector | None = None  # [rad/s]


PerJoint = Vector | float  # a number applies to every joint


class StepReferenceConfig(_Strict):
    kind: Literal["step"]
    amplitude: PerJoint  # [rad]
    step_time: PerJoint  # [s]
    initial: PerJoint | None = None  # [rad]


class SinusoidReferenceConfig(_Strict):
    kind: Literal["sinusoid"]
    amplitude: PerJoint  # [rad]
    frequency: PerJoint  # [Hz]
    phase: PerJoint | None = None  # [rad]
    phase_per_joint: float = 0.0  # [rad] added to joint j's phase j times
    offset: PerJoint | Literal["initial"] | None = None  # [rad]; "initial": around initial.q


class NoDisturbanceConfig(_Strict):
    kind: Literal["none"] = "none"


class StepDisturbanceConfig(_Strict):
    kind: Literal["step"]
    time: float  # [s]
    amplitude: Vector  # [N·m]


class SinusoidDisturbanceConfig(_Strict):
    kind: Literal["sinusoid"]
    amplitude: Vector  # [N·m]
    frequency: float  # [Hz]
    phase: float = 0.0  # [rad]


Gains = Vector | float | None  # None: defaulted from the nominal model (default_joint_gains)
Centres = list[list[float]] | list[list[list[float]]]
ErrorScale = float | Vector | list[Vector] | Literal["auto"]


def _paper_centres() -> Centres:
    return [list(row) for row in PAPER_CENTRES]


class PDConfig(_Strict):
    type: Literal["pd", "pdg"]
    kp: Gains = None  # [N·m/rad]
    kd: Gains = None  # [N·m·s/rad]


class ComputedTorqueConfig(_Strict):
    type: Literal["ctc"]
    kp: Gains = None  # [1/s²], default ω² = 100
    kd: Gains = None  # [1/s], default 2ζω = 20


class RBFNNConfig(_Strict):
    type: Literal["pdg_rbfnn"]
    kp: Gains = None
    kd: Gains = None
    alpha: float = PAPER_ALPHA
    centres: Centres = Field(default_factory=_paper_centres)
    widths: Vector | float | list[Vector] = 1.0
    layout: Literal["per_joint", "stacked"] = "per_joint"
    initial_weights: float | list[Vector] = 0.0
    leakage: float = 0.0  # σ-modification, 0 = the paper's law
    error_scale: ErrorScale = "auto"  # [rad, rad/s] per joint; "auto": expected error range


class FilteredRBFConfig(_Strict):
    type: Literal["rbfnn_filtered"]
    kd: Gains = None  # [N·m·s/rad]
    lam: Vector | float | None = None  # Λ [1/s]; default K_p/K_d of the default gains
    gamma: float = 10.0
    sigma: float = 0.0
    centres: Centres = Field(default_factory=_paper_centres)
    widths: Vector | float | list[Vector] = 1.0
    error_scale: ErrorScale = "auto"
    initial_weights: float | list[Vector] = 0.0


ControllerConfig = Annotated[
    PDConfig | ComputedTorqueConfig | RBFNNConfig | FilteredRBFConfig,
    Field(discriminator="type"),
]
CONTROLLER_CONFIGS: dict[str, type[BaseModel]] = {
    "pd": PDConfig,
    "pdg": PDConfig,
    "ctc": ComputedTorqueConfig,
    "pdg_rbfnn": RBFNNConfig,
    "rbfnn_filtered": FilteredRBFConfig,
}


class ExperimentConfig(_Strict):
    """A validated experiment (see the module docstring for the file format)."""

    name: str
    title: str = ""
    description: str = ""
    duration: float  # [s]
    control_period: float = 1e-3  # [s]
    plant_step: float | None = None  # [s]
    integrator: Literal["rk4", "semi_implicit_euler"] = "rk4"
    max_speed: float = 100.0  # [rad/s]
    delay_samples: int = 0
    aggregation: Literal["sum", "mean", "norm"] = "sum"
    plant: ModelSourceConfig
    nominal: ModelSourceConfig
    initial: InitialConfig = InitialConfig()
    reference: Annotated[
        StepReferenceConfig | SinusoidReferenceConfig, Field(discriminator="kind")
    ]
    disturbance: Annotated[
        NoDisturbanceConfig | StepDisturbanceConfig | SinusoidDisturbanceConfig,
        Field(discriminator="kind"),
    ] = NoDisturbanceConfig()
    controllers: dict[str, ControllerConfig]
    provenance: dict[str, str | float | int | list[float] | list[str]] = Field(
        default_factory=dict
    )

    @model_validator(mode="after")
    def _some_controller(self) -> ExperimentConfig:
        if not self.controllers:
            raise ValueError("list at least one [controllers.NAME] table")
        return self


def _format_validation_error(exc: ValidationError, source: str | Path | None) -> ConfigError:
    """The first pydantic error as one line naming the key, with valid keys where useful."""
    error = exc.errors()[0]
    location = [str(part) for part in error["loc"]]
    # Drop pydantic's union-branch tags ("step", "pdg_rbfnn", ...) from the dotted key.
    tags = {"step", "sinusoid", "none", "function-after", *CONTROLLER_CONFIGS}
    cleaned: list[str] = []
    for index, part in enumerate(location):
        if part in tags and index > 0 and location[index - 1] in {"reference", "disturbance"}:
            continue
        if part in tags and len(cleaned) >= 2 and cleaned[-2] == "controllers":
            continue
        cleaned.append(part)
    key = ".".join(cleaned)
    message = str(error["msg"])
    if error["type"] == "extra_forbidden":
        valid = _valid_keys(cleaned[:-1], location)
        message = f"unknown key; valid keys here: {', '.join(valid)}" if valid else "unknown key"
    elif error["type"] == "missing":
        message = "required key is missing"
    elif "input" in error and error["type"] not in ("value_error",):
        message = f"{message}, got {error['input']!r}"
    message = message.removeprefix("Value error, ")
    return ConfigError(message, source=source, field=key or None)


def _valid_keys(parent: Sequence[str], location: Sequence[str]) -> list[str]:
    model: type[BaseModel] = ExperimentConfig
    if not parent:
        return list(ExperimentConfig.model_fields)
    head = parent[0]
    if head == "controllers" and len(parent) >= 2:
        kind = next((part for part in location if part in CONTROLLER_CONFIGS), "pdg")
        return list(CONTROLLER_CONFIGS[kind].model_fields)
    nested: dict[str, type[BaseModel]] = {
        "plant": ModelSourceConfig,
        "nominal": ModelSourceConfig,
        "initial": InitialConfig,
        "disturbance": StepDisturbanceConfig,
    }
    if head == "reference":
        model = SinusoidReferenceConfig if "sinusoid" in location else StepReferenceConfig
    elif head in nested:
        model = nested[head]
    else:
        return []
    return list(model.model_fields)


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
        raise ConfigError(f"expected KEY=VALUE, got {assignment!r}", field="--set")
    parts = key.split(".")
    node = raw
    for depth, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(
                f"{'.'.join(parts[: depth + 1])} is a value, not a table", field=f"--set {key}"
            )
        node = child
    value = parse_value(text.strip())
    if parts[-1] == "urdf" and isinstance(value, str):
        value = str(Path(value).resolve())
    node[parts[-1]] = value
    if parts[:1] in (["plant"], ["nominal"]) and parts[-1] in ("urdf", "robot"):
        # Choosing one source replaces the other.
        node.pop("robot" if parts[-1] == "urdf" else "urdf", None)


def _resolve_paths(raw: dict[str, Any], base: Path) -> None:
    for section in ("plant", "nominal"):
        table = raw.get(section)
        if isinstance(table, dict) and isinstance(table.get("urdf"), str):
            table["urdf"] = str((base / table["urdf"]).resolve())


def _tag_controllers(raw: dict[str, Any]) -> None:
    controllers = raw.get("controllers")
    if isinstance(controllers, dict):
        for name, table in controllers.items():
            if isinstance(table, dict):
                table.setdefault("type", name)
                if table["type"] not in CONTROLLER_KINDS:
                    raise ConfigError(
                        f"unknown controller type {table['type']!r}; expected one of "
                        f"{', '.join(CONTROLLER_KINDS)}",
                        field=f"controllers.{name}.type",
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
            raise _format_validation_error(exc, source) from None
        except ConfigError as exc:
            raise ConfigError(exc.message, source=source, field=exc.field) from None
        return cls(config, source, tuple(overrides))

    @classmethod
    def load(cls, path: str | Path, overrides: Sequence[str] = ()) -> Experiment:
        """Read, resolve paths, apply ``overrides`` and validate an experiment file."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError("file not found", source=path) from None
        except IsADirectoryError:
            raise ConfigError("is a directory, expected a TOML file", source=path) from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"malformed TOML ({exc})", source=path) from None
        return cls.from_dict(raw, source=path, overrides=overrides, base=path.parent)

    def with_overrides(self, overrides: Sequence[str]) -> Experiment:
        """A copy with more ``--set`` assignments applied (paths relative to the cwd)."""
        changed = Experiment.from_dict(self.to_dict(), source=self.source, overrides=overrides)
        return replace(changed, overrides=(*self.overrides, *overrides))

    def with_controllers(self, names: Sequence[str]) -> Experiment:
        """A copy that runs only the controllers ``names`` (in that order)."""
        raw = self.to_dict()
        raw["controllers"] = {name: raw["controllers"][name] for name in names}
        return replace(self, config=ExperimentConfig.model_validate(raw))

    def to_dict(self) -> dict[str, Any]:
        return self.config.model_dump(mode="json", exclude_none=True)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    @property
    def name(self) -> str:
        return self.config.name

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

    def models(self) -> tuple[ArmModel, ArmModel]:
        """(plant, nominal)."""
        plant = _wrap(self.source, "plant", self.config.plant.load)
        nominal = _wrap(self.source, "nominal", self.config.nominal.load)
        if plant.n != nominal.n:
            raise ConfigError(
                f"the plant has {plant.n} joints but the nominal model {nominal.n}",
                source=self.source,
                field="nominal",
            )
        return plant, nominal

    def reference(self, n: int | None = None) -> Reference:
        """The reference for an ``n``-joint arm (numbers in the file apply to every joint)."""
        r = self.config.reference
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

    def disturbance(self) -> Disturbance | None:
        d = self.config.disturbance
        if isinstance(d, StepDisturbanceConfig):
            return StepDisturbance(d.time, tuple(d.amplitude))
        if isinstance(d, SinusoidDisturbanceConfig):
            return SinusoidDisturbance(tuple(d.amplitude), d.frequency, d.phase)
        return None

    def controller(self, name: str, nominal: ArmModel) -> Controller:
        """Controller ``name``, built on the nominal model (defaults from it where unset)."""
        if name not in self.config.controllers:
            raise ConfigError(
                f"no controller {name!r}; the file has {', '.join(self.config.controllers)}",
                source=self.source,
                field="controllers",
            )
        q0, _ = self.initial_state(nominal.n)
        start = np.zeros(nominal.n) if q0 is None else q0
        times = np.linspace(0.0, self.config.duration, 2001)
        reference = self.reference(nominal.n)
        return _wrap(
            self.source,
            f"controllers.{name}",
            lambda: build_controller(
                self.config.controllers[name], nominal, q0=start, reference=reference, times=times
            ),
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

    def check(self) -> None:
        """Build everything once, so that bad input fails before any run or write."""
        self.settings()
        plant, nominal = self.models()
        reference = self.reference(plant.n)
        if reference.n != plant.n:
            raise ConfigError(
                f"the reference has {reference.n} joints, the arm {plant.n}",
                source=self.source,
                field="reference.amplitude",
            )
        disturbance = self.disturbance()
        if disturbance is not None:
            _wrap(self.source, "", lambda: disturbance.sample(np.zeros(1), plant.n))
        self.initial_state(plant.n)
        for name in self.config.controllers:
            self.controller(name, nominal)


def _wrap(source: Path | None, prefix: str, build: Any) -> Any:
    """Run ``build`` and re-raise a toolkit error with the experiment file and key prefix."""
    try:
        return build()
    except PdrbfError as exc:
        if exc.source is not None and exc.source != str(source):
            # An error in another file (a URDF): keep its own one-line text, say where from.
            raise ConfigError(str(exc), source=source, field=prefix or None) from None
        field = ".".join(part for part in (prefix, exc.field or "") if part) or None
        raise ConfigError(exc.message, source=source, field=field) from None


def expected_error_scale(reference: Reference, q0: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``error_scale = "auto"``: per joint (s_e [rad], s_ė [rad/s]), ``(n, 2)``.

    s_e = max(max_t |q_d(t) - q0|, 0.05 rad): the largest error the joint can see (its
    distance to the reference); s_ė = max(max_t |q̇_d(t)|, 2 s⁻¹ · s_e). Table 3's unit
    centres then span the expected error range of each joint.
    """
    q_d, v_d, _ = reference.evaluate(times)
    error = np.maximum(np.abs(q_d - q0).max(axis=0), 0.05)
    rate = np.maximum(np.abs(v_d).max(axis=0), 2.0 * error)
    return np.column_stack([error, rate])


def build_controller(
    config: PDConfig | ComputedTorqueConfig | RBFNNConfig | FilteredRBFConfig,
    nominal: ArmModel,
    *,
    q0: np.ndarray,
    reference: Reference,
    times: np.ndarray,
) -> Controller:
    """A controller from its validated table, on the nominal model.

    Unset PD gains default to :func:`~pdrbf_pin.controllers.default_joint_gains` at ``q0``;
    ``error_scale = "auto"`` to :func:`expected_error_scale` of ``reference`` over ``times``.
    """
    if isinstance(config, ComputedTorqueConfig):
        return ComputedTorqueController(nominal, config.kp, config.kd)
    default_kp, default_kd = default_joint_gains(nominal, q0)
    kd = default_kd if config.kd is None else config.kd
    if isinstance(config, PDConfig | RBFNNConfig):
        kp = default_kp if config.kp is None else config.kp
    scale: Any = 1.0
    if isinstance(config, RBFNNConfig | FilteredRBFConfig):
        scale = config.error_scale
        if scale == "auto":
            scale = expected_error_scale(reference, q0, times)
    if isinstance(config, RBFNNConfig):
        return RBFNNController(
            nominal,
            kp,
            kd,
            alpha=config.alpha,
            centres=config.centres,
            widths=config.widths,
            layout=config.layout,
            initial_weights=config.initial_weights,
            leakage=config.leakage,
            error_scale=scale,
        )
    if isinstance(config, FilteredRBFConfig):
        lam = default_kp / default_kd if config.lam is None else config.lam
        return FilteredRBFController(
            nominal,
            kd,
            lam,
            gamma=config.gamma,
            sigma=config.sigma,
            centres=config.centres,
            widths=config.widths,
            error_scale=scale,
            initial_weights=config.initial_weights,
        )
    if config.type == "pdg":
        return PDGravityController(nominal, kp, kd)
    return PDController(nominal.n, kp, kd)


# ---------------------------------------------------------------------------- running


@dataclass
class ControllerRun:
    """One controller's run of an experiment."""

    name: str
    result: SimulationResult
    metrics: Metrics


@dataclass
class ExperimentRun:
    """Every controller's run of one experiment, in the file's order."""

    experiment: Experiment
    runs: dict[str, ControllerRun] = field(default_factory=dict)

    def metrics_dict(self) -> dict[str, Any]:
        """The ``--json`` contract: ``{"controllers": {NAME: {"aggregate", "joints"}}, ...}``."""
        controllers = {}
        for name, run in self.runs.items():
            entry = run.metrics.to_dict()
            entry["diverged"] = run.result.diverged
            entry["diverged_at"] = run.result.diverged_at
            entry["reason"] = run.result.reason
            entry["adaptation_steps"] = run.result.adaptation_steps
            controllers[name] = entry
        return {
            "experiment": self.experiment.name,
            "aggregation": self.experiment.config.aggregation,
            "duration": self.experiment.config.duration,
            "controllers": controllers,
            "improvement_pct": improvement(self),
        }


def improvement(run: ExperimentRun) -> dict[str, dict[str, float]]:
    """Per controller after the first: 100·(baseline - controller)/baseline per aggregate index.

    The baseline is the first controller of the file (PD+G in the paper's files), as in
    the paper's Table 9.
    """
    names = list(run.runs)
    if len(names) < 2:
        return {}
    base = run.runs[names[0]].metrics.aggregate
    out: dict[str, dict[str, float]] = {}
    for name in names[1:]:
        other = run.runs[name].metrics.aggregate
        out[name] = {
            key: 100.0 * (getattr(base, key) - getattr(other, key)) / getattr(base, key)
            for key in ("itae", "ise", "iae", "rmse")
        }
    return out


def run_controller(experiment: Experiment, name: str) -> ControllerRun:
    """Build and run one controller of ``experiment``."""
    settings = experiment.settings()
    plant, nominal = experiment.models()
    reference = experiment.reference(plant.n)
    q0, v0 = experiment.initial_state(plant.n)
    controller = experiment.controller(name, nominal)
    result = simulate(
        plant,
        controller,
        reference,
        settings,
        q0=q0,
        v0=v0,
        disturbance=experiment.disturbance(),
        name=name,
    )
    steps = reference.step_instants() if isinstance(reference, StepReference) else None
    metrics = compute_metrics(
        result, aggregation=experiment.config.aggregation, step_instants=steps
    )
    return ControllerRun(name, result, metrics)


def _run_job(job: tuple[dict[str, Any], str | None, str]) -> ControllerRun:
    raw, source, name = job
    experiment = Experiment.from_dict(raw, source=Path(source) if source else None)
    return run_controller(experiment, name)


def run_experiments(
    experiments: Sequence[Experiment], *, jobs: int = 1, progress: Any = None
) -> list[ExperimentRun]:
    """Run every controller of every experiment, in ``jobs`` processes.

    Args:
        experiments: Validated experiments (checked with :meth:`Experiment.check` first).
        jobs: Worker processes; 1 runs in this process.
        progress: Called with the number of finished runs after each one.
    """
    for experiment in experiments:
        experiment.check()
    tasks = [
        (experiment.to_dict(), str(experiment.source) if experiment.source else None, name)
        for experiment in experiments
        for name in experiment.config.controllers
    ]
    if jobs <= 1 or len(tasks) == 1:
        results = []
        for task in tasks:
            results.append(_run_job(task))
            if progress is not None:
                progress(1)
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_run_job, task) for task in tasks]
            results = []
            for future in futures:
                results.append(future.result())
                if progress is not None:
                    progress(1)
    runs = [ExperimentRun(experiment) for experiment in experiments]
    index = 0
    for experiment_run in runs:
        for name in experiment_run.experiment.config.controllers:
            experiment_run.runs[name] = results[index]
            index += 1
    return runs


def run_experiment(experiment: Experiment, *, jobs: int = 1) -> ExperimentRun:
    """Run every controller of one experiment."""
    return run_experiments([experiment], jobs=jobs)[0]


# ---------------------------------------------------------------------------- saving


def save_run(run: ExperimentRun, out_dir: str | Path, *, figures: bool = True) -> Path:
    """Write a results directory atomically (built aside, then moved into place).

    Contents: ``experiment.toml`` (resolved), ``metrics.json``, ``trajectories/NAME.npz``,
    ``figures/*.png`` and ``README.md`` (a short report).
    """
    out_dir = Path(out_dir)
    with atomic_directory(out_dir) as staging:
        atomic_write_text(staging / "experiment.toml", run.experiment.to_toml())
        payload = run.metrics_dict()
        atomic_write_text(staging / "metrics.json", json.dumps(payload, indent=2) + "\n")
        for name, controller_run in run.runs.items():
            controller_run.result.to_npz(staging / "trajectories" / f"{name}.npz")
        if figures:
            from .plots import save_experiment_figures

            save_experiment_figures(run, staging / "figures")
        atomic_write_text(staging / "README.md", run_summary_markdown(run))
    return out_dir


def metrics_table(run: ExperimentRun) -> list[list[str]]:
    """Rows of the per-controller metrics table (header first), for printing.

    A diverged run adds a one-cell row saying when and why.
    """
    steps = any(
        joint.settling_time_s is not None or joint.overshoot_pct is not None
        for controller_run in run.runs.values()
        for joint in controller_run.metrics.joints
    )
    rows = [["controller", "ITAE", "ISE", "IAE", "RMSE"]]
    if steps:
        rows[0] += ["joint", "settling [s]", "overshoot [%]"]
    for name, controller_run in run.runs.items():
        aggregate = controller_run.metrics.aggregate
        if not steps:
            values = (aggregate.itae, aggregate.ise, aggregate.iae, aggregate.rmse)
            rows.append([name, *(f"{v:.4g}" for v in values)])
        for index, joint in enumerate(controller_run.metrics.joints if steps else ()):
            values = (aggregate.itae, aggregate.ise, aggregate.iae, aggregate.rmse)
            head = [name, *(f"{v:.4g}" for v in values)] if index == 0 else [""] * 5
            settling = "-" if joint.settling_time_s is None else f"{joint.settling_time_s:.3f}"
            overshoot = "-" if joint.overshoot_pct is None else f"{joint.overshoot_pct:.2f}"
            rows.append([*head, f"q{index + 1}", settling, overshoot])
        result = controller_run.result
        if result.diverged:
            rows.append([f"  {name} DIVERGED at t = {result.diverged_at:g} s: {result.reason}"])
    return rows


def format_table(rows: list[list[str]]) -> str:
    """Plain-text columns; one-cell rows are printed as they are."""
    full = [row for row in rows if len(row) == len(rows[0])]
    widths = [max(len(row[i]) for row in full) for i in range(len(rows[0]))]
    lines = []
    for row in rows:
        cells = zip(row, widths, strict=False) if len(row) == len(widths) else [(row[0], 0)]
        lines.append("  ".join(cell.ljust(width) for cell, width in cells).rstrip())
    return "\n".join(lines)


def run_summary_markdown(run: ExperimentRun) -> str:
    """A short Markdown report of one experiment's results directory."""
    config = run.experiment.config
    lines = [f"# {config.title or config.name}", ""]
    if config.description:
        lines += [config.description, ""]
    lines += [
        f"Duration {config.duration:g} s, control period {config.control_period:g} s, "
        f"integrator {config.integrator}, aggregation over joints: {config.aggregation}.",
        "",
        "```",
        format_table(metrics_table(run)),
        "```",
        "",
        "Files: `experiment.toml` (resolved; rerun with `pdrbf run experiment.toml`), "
        "`metrics.json`, `trajectories/*.npz`, `figures/*.png`.",
        "",
    ]
    return "\n".join(lines)


def load_results(directory: str | Path) -> tuple[Experiment, dict[str, SimulationResult]]:
    """A results directory written by :func:`save_run`: its experiment and trajectories.

    Raises:
        ResultsError: missing directory, ``experiment.toml`` or trajectories.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ResultsError("no such results directory", source=directory)
    files = sorted((directory / "trajectories").glob("*.npz"))
    if not files:
        raise ResultsError("no trajectories/*.npz in this results directory", source=directory)
    experiment_file = directory / "experiment.toml"
    if not experiment_file.is_file():
        raise ResultsError("no experiment.toml in this results directory", source=directory)
    experiment = Experiment.load(experiment_file)
    runs = {path.stem: SimulationResult.from_npz(path) for path in files}
    order = [name for name in experiment.config.controllers if name in runs]
    return experiment, {name: runs[name] for name in order + sorted(set(runs) - set(order))}
