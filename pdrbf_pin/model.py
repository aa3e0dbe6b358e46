"""Arm models: loading, validation, and the dynamics of eq. (1), all computed by Pinocchio.

The equation of motion the toolkit uses is the paper's eq. (1)::

    D(q) q̈ + C(q, q̇) q̇ + G(q) + B q̇ = τ          (τ_d is added to τ by the simulator)

``D``, ``C`` and ``G`` come from Pinocchio (CRBA, Christoffel-consistent Coriolis matrix,
generalized gravity); ``B`` is the diagonal of the URDF joints' ``<dynamics damping>``. Forward
dynamics is ABA applied to ``τ - B q̇``, inverse dynamics is RNEA plus ``B q̇``. Nothing here
is written by hand: the paper's closed forms (2)-(5) are used in the tests only, as an
independent check.

Shapes: joint vectors ``(n,)``, matrices ``(n, n)``; units SI, angles in rad.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import ModelError, UnknownRobotError, UrdfError

FloatArray = np.ndarray

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: Relative slack allowed when checking the triangle inequality of principal moments.
TRIANGLE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RobotEntry:
    """An example-robot-data robot the toolkit knows how to turn into a fixed-base arm.

    Attributes:
        name: Name used in experiment files and on the command line.
        loader: Key of ``example_robot_data.ROBOTS``.
        locked_joints: Joints removed from the model (held at zero), e.g. gripper fingers.
        end_effector: Frame whose origin is the end-effector position.
        description: One line for listings.
    """

    name: str
    loader: str
    locked_joints: tuple[str, ...]
    end_effector: str
    description: str


ROBOTS: dict[str, RobotEntry] = {
    entry.name: entry
    for entry in (
        RobotEntry("ur5", "ur5", (), "tool0", "Universal Robots UR5, 6 DOF"),
        RobotEntry(
            "panda",
            "panda",
            ("panda_finger_joint1", "panda_finger_joint2"),
            "panda_hand_tcp",
            "Franka Emika Panda, 7 DOF (fingers locked)",
        ),
        RobotEntry(
            "double_pendulum", "double_pendulum", (), "link2", "example-robot-data double pendulum"
        ),
    )
}


@dataclass(frozen=True)
class RobotSource:
    """Where an arm's description comes from (what a results directory records).

    Attributes:
        urdf: Absolute path of the URDF file.
        package_dirs: Directories that resolve ``package://`` mesh paths.
        locked_joints: Joints locked at zero when the model was built.
        robot: example-robot-data name, when loaded by name.
    """

    urdf: Path
    package_dirs: tuple[Path, ...] = ()
    locked_joints: tuple[str, ...] = ()
    robot: str | None = None


def robot_source(name: str) -> tuple[RobotSource, RobotEntry]:
    """Resolve an example-robot-data robot name to its URDF file, without loading meshes."""
    entry = ROBOTS.get(name)
    if entry is None:
        raise UnknownRobotError(
            f"unknown robot {name!r}; expected one of {', '.join(sorted(ROBOTS))}",
            field="robot",
        )
    import example_robot_data as erd
    from example_robot_data.robots_loader import getModelPath

    loader = erd.ROBOTS[entry.loader]
    subpath = str(Path(loader.path) / loader.urdf_subpath / loader.urdf_filename)
    robots_dir = Path(getModelPath(subpath)).resolve()
    # Mesh paths read ``package://example-robot-data/robots/ur_description/...``: they resolve
    # against the folder above ``example-robot-data`` (older releases name the package alone).
    source = RobotSource(
        urdf=robots_dir / subpath,
        package_dirs=(robots_dir.parent.parent, robots_dir),
        locked_joints=entry.locked_joints,
        robot=name,
    )
    return source, entry


# ----------------------------------------------------------------------------- validation


def _floats(text: str | None, count: int, where: str, path: Path, default: str) -> list[float]:
    raw = (text if text is not None else default).split()
    expected = "a number" if count == 1 else f"{count} numbers"
    try:
        values = [float(token) for token in raw]
    except ValueError:
        raise UrdfError(f"expected {expected}, got {text!r}", source=path, field=where) from None
    if len(values) != count:
        raise UrdfError(f"expected {expected}, got {text!r}", source=path, field=where)
    if not all(math.isfinite(value) for value in values):
        raise UrdfError(f"expected finite values, got {text!r}", source=path, field=where)
    return values


def inertia_matrix(element: ET.Element, where: str, path: Path) -> FloatArray:
    """The 3×3 inertia tensor [kg·m²] of an ``<inertia>`` element."""
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    values = {}
    for name in names:
        values[name] = _floats(element.get(name), 1, f"{where} {name}", path, "0")[0]
    return np.array(
        [
            [values["ixx"], values["ixy"], values["ixz"]],
            [values["ixy"], values["iyy"], values["iyz"]],
            [values["ixz"], values["iyz"], values["izz"]],
        ]
    )


def check_inertia(inertia: FloatArray, where: str, path: Path | str) -> None:
    """Raise :class:`UrdfError` unless ``inertia`` is positive-definite and obeys the triangle
    inequality of its principal moments (a physically realisable rigid body)."""
    moments = np.linalg.eigvalsh(inertia)
    if moments[0] <= 0.0:
        raise UrdfError(
            f"inertia is not positive-definite (principal moments {moments.tolist()})",
            source=path,
            field=where,
        )
    total = float(moments.sum())
    if 2.0 * float(moments.max()) > total * (1.0 + TRIANGLE_TOLERANCE):
        raise UrdfError(
            "inertia violates the triangle inequality of principal moments "
            f"({moments.tolist()}: the largest exceeds the sum of the other two)",
            source=path,
            field=where,
        )


def parse_urdf(path: Path) -> ET.Element:
    """Read a URDF file into an XML tree, with one-line errors for missing or malformed files."""
    if not path.is_file():
        raise UrdfError("file not found", source=path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UrdfError(f"malformed XML ({exc})", source=path) from None
    except OSError as exc:
        raise UrdfError(f"cannot read file ({exc.strerror})", source=path) from None
    if root.tag != "robot":
        raise UrdfError(f"root element is <{root.tag}>, expected <robot>", source=path)
    return root


def validate_urdf(root: ET.Element, path: Path, locked_joints: Sequence[str] = ()) -> None:
    """Check that a URDF tree describes a fixed-base serial arm with physical inertias.

    Raises:
        UrdfError: naming the file and the element at fault.
    """
    links = {link.get("name"): link for link in root.findall("link")}
    if not links:
        raise UrdfError("no <link> elements", source=path)
    # Links moved directly by an actuated joint must carry mass; links welded by fixed joints
    # may be massless frames (UR5's ee_link has an <inertial> of mass 0, say).
    moved: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name", "?")
        kind = joint.get("type", "")
        where = f"joint {name!r}"
        if kind not in SUPPORTED_JOINT_TYPES:
            raise UrdfError(
                f"type {kind!r} is not supported (fixed-base serial arms only: "
                f"{', '.join(SUPPORTED_JOINT_TYPES)})",
                source=path,
                field=where,
            )
        if joint.find("mimic") is not None and name not in locked_joints:
            raise UrdfError("mimic joints are not supported", source=path, field=where)
        child = joint.find("child")
        child_name = child.get("link") if child is not None else None
        if child_name not in links:
            raise UrdfError(f"child link {child_name!r} is not defined", source=path, field=where)
        origin = joint.find("origin")
        if origin is not None:
            _floats(origin.get("xyz"), 3, f"{where} <origin> xyz", path, "0 0 0")
            _floats(origin.get("rpy"), 3, f"{where} <origin> rpy", path, "0 0 0")
        dynamics = joint.find("dynamics")
        if dynamics is not None:
            for attribute in ("damping", "friction"):
                value = _floats(
                    dynamics.get(attribute), 1, f"{where} <dynamics> {attribute}", path, "0"
                )[0]
                if value < 0.0:
                    raise UrdfError(
                        f"{attribute} must be >= 0, got {value}",
                        source=path,
                        field=f"{where} <dynamics>",
                    )
        if kind != "fixed" and name not in locked_joints:
            moved.add(str(child_name))
            if links[child_name].find("inertial") is None:
                raise UrdfError(
                    f"link {child_name!r}, moved by joint {name!r}, has no <inertial>",
                    source=path,
                    field=f"link {child_name!r}",
                )
    for link_name, link in links.items():
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"link {link_name!r} <inertial>"
        mass_element = inertial.find("mass")
        if mass_element is None:
            raise UrdfError("missing <mass>", source=path, field=where)
        mass = _floats(mass_element.get("value"), 1, f"{where} <mass>", path, "")[0]
        if mass < 0.0 or (mass == 0.0 and link_name in moved):
            raise UrdfError(f"mass must be > 0, got {mass}", source=path, field=f"{where} <mass>")
        origin = inertial.find("origin")
        if origin is not None:
            _floats(origin.get("xyz"), 3, f"{where} <origin> xyz", path, "0 0 0")
            _floats(origin.get("rpy"), 3, f"{where} <origin> rpy", path, "0 0 0")
        inertia_element = inertial.find("inertia")
        if inertia_element is None:
            raise UrdfError("missing <inertia>", source=path, field=where)
        if mass == 0.0:
            continue
        check_inertia(
            inertia_matrix(inertia_element, f"{where} <inertia>", path), f"{where} <inertia>", path
        )


def _continuous_as_revolute(root: ET.Element) -> bool:
    """Rewrite continuous joints as unbounded revolute ones, so that nq == nv (angles)."""
    changed = False
    for joint in root.findall("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="1e6", velocity="1e6")
            limit.set("lower", str(-1e9))
            limit.set("upper", str(1e9))
            changed = True
    return changed


# ----------------------------------------------------------------------------- the model


class ArmModel:
    """A fixed-base serial arm, with Pinocchio as its only source of dynamics.

    Build one with :meth:`from_urdf`, :meth:`from_robot` or :meth:`load`. An ``ArmModel`` owns
    one ``pinocchio.Data`` for its own methods (not thread-safe); simulators make their own
    with :meth:`new_data`.

    Attributes:
        model: The wrapped ``pinocchio.Model`` (do not mutate).
        source: Where the description came from.
        end_effector: Frame name whose origin :meth:`end_effector_position` returns.
    """

    def __init__(self, model: pin.Model, source: RobotSource, end_effector: str | None = None):
        if model.nq != model.nv:
            raise ModelError(
                f"configuration size {model.nq} != velocity size {model.nv}",
                source=source.urdf,
            )
        self.model = model
        self.source = source
        self._data = model.createData()
        self.end_effector = end_effector or model.frames[len(model.frames) - 1].name
        if not model.existFrame(self.end_effector):
            raise ModelError(f"no frame named {self.end_effector!r}", source=source.urdf)
        self._ee_frame_id = model.getFrameId(self.end_effector)
        self.damping: FloatArray = np.array(model.damping, dtype=float).copy()  # [N·m·s/rad]
        self.damping.setflags(write=False)

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        locked_joints: Sequence[str] = (),
        package_dirs: Sequence[str | Path] = (),
        end_effector: str | None = None,
        robot: str | None = None,
    ) -> ArmModel:
        """Load and validate a fixed-base serial arm from a URDF file.

        Args:
            path: URDF file.
            locked_joints: Joints to remove from the model, held at zero (e.g. fingers).
            package_dirs: Folders resolving ``package://`` mesh paths (for the viewer).
            end_effector: Frame used as end effector; default: the last frame of the model.
            robot: example-robot-data name, recorded in :attr:`source` when loaded by name.

        Raises:
            UrdfError: missing, malformed or physically invalid file.
            ModelError: the file is valid but is not a serial arm the toolkit supports.
        """
        path = Path(path).resolve()
        root = parse_urdf(path)
        validate_urdf(root, path, locked_joints)
        try:
            if _continuous_as_revolute(root):
                model = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"))
            else:
                model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise UrdfError(f"Pinocchio cannot build a model ({exc})", source=path) from None
        if locked_joints:
            missing = [name for name in locked_joints if not model.existJointName(name)]
            if missing:
                raise ModelError(f"cannot lock unknown joints {missing}", source=path)
            ids = [model.getJointId(name) for name in locked_joints]
            model = pin.buildReducedModel(model, ids, pin.neutral(model))
        if model.nv == 0:
            raise ModelError("the arm has no movable joint", source=path)
        for joint_id in range(2, model.njoints):
            if model.parents[joint_id] != joint_id - 1:
                raise ModelError(
                    f"joint {model.names[joint_id]!r} does not follow "
                    f"{model.names[joint_id - 1]!r}: only serial chains are supported",
                    source=path,
                )
        for joint_id in range(1, model.njoints):
            if model.joints[joint_id].nv != 1:
                raise ModelError(
                    f"joint {model.names[joint_id]!r} has {model.joints[joint_id].nv} DOF; "
                    "only 1-DOF joints are supported",
                    source=path,
                )
        source = RobotSource(
            urdf=path,
            package_dirs=tuple(Path(d).resolve() for d in package_dirs) or (path.parent,),
            locked_joints=tuple(locked_joints),
            robot=robot,
        )
        return cls(model, source, end_effector)

    @classmethod
    def from_robot(cls, name: str) -> ArmModel:
        """Load an example-robot-data robot by name (see :data:`ROBOTS`)."""
        source, entry = robot_source(name)
        return cls.from_urdf(
            source.urdf,
            locked_joints=source.locked_joints,
            package_dirs=source.package_dirs,
            end_effector=entry.end_effector,
            robot=name,
        )

    @classmethod
    def load(cls, *, urdf: str | Path | None = None, robot: str | None = None) -> ArmModel:
        """Load from exactly one of a URDF path or an example-robot-data name."""
        if (urdf is None) == (robot is None):
            raise ModelError("give exactly one of a URDF path or a robot name")
        return cls.from_urdf(urdf) if urdf is not None else cls.from_robot(str(robot))

    # -- description ------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom)."""
        return int(self.model.nv)

    @property
    def name(self) -> str:
        return self.source.robot or str(self.model.name)

    @property
    def joint_names(self) -> list[str]:
        return [str(name) for name in list(self.model.names)[1:]]

    @property
    def lower_limits(self) -> FloatArray:
        """Lower position limits [rad or m], ``(n,)``."""
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper_limits(self) -> FloatArray:
        """Upper position limits [rad or m], ``(n,)``."""
        return np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def B(self) -> FloatArray:
        """Viscous damping matrix ``diag(b)`` [N·m·s/rad], ``(n, n)``, from the URDF."""
        return np.diag(self.damping)

    def new_data(self) -> pin.Data:
        """A fresh ``pinocchio.Data`` for a caller that runs its own loop."""
        return self.model.createData()

    # -- dynamics ---------------------------------------------------------------------------

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """D(q) [kg·m²], the full symmetric joint-space inertia matrix, ``(n, n)``."""
        upper = pin.crba(self.model, self._data, np.asarray(q, dtype=float))
        return np.triu(upper) + np.triu(upper, 1).T

    def coriolis_matrix(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """C(q, q̇) [N·m·s/rad], Pinocchio's Christoffel-consistent matrix, ``(n, n)``.

        It satisfies Ḋ = C + Cᵀ, hence Ḋ - 2C is skew-symmetric.
        """
        return np.array(
            pin.computeCoriolisMatrix(
                self.model, self._data, np.asarray(q, dtype=float), np.asarray(v, dtype=float)
            )
        )

    def gravity(self, q: FloatArray) -> FloatArray:
        """G(q) [N·m], generalized gravity, ``(n,)``."""
        return np.array(
            pin.computeGeneralizedGravity(self.model, self._data, np.asarray(q, dtype=float))
        )

    def forward_dynamics(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        """q̈ [rad/s²] = ABA(q, q̇, τ - B q̇), ``(n,)``."""
        v = np.asarray(v, dtype=float)
        return np.array(
            pin.aba(
                self.model,
                self._data,
                np.asarray(q, dtype=float),
                v,
                np.asarray(tau, dtype=float) - self.damping * v,
            )
        )

    def inverse_dynamics(self, q: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
        """τ [N·m] = RNEA(q, q̇, q̈) + B q̇, ``(n,)``."""
        v = np.asarray(v, dtype=float)
        tau = pin.rnea(
            self.model, self._data, np.asarray(q, dtype=float), v, np.asarray(a, dtype=float)
        )
        return np.array(tau) + self.damping * v

    def mass_matrix_derivative(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """Ḋ(q, q̇) [kg·m²/s] from Pinocchio's analytical RNEA derivatives, ``(n, n)``.

        RNEA(q, 0, a) = D(q) a + G(q), so column j of Ḋ is
        (∂RNEA/∂q(q, 0, e_j) - ∂G/∂q(q)) q̇. This uses neither C nor finite differences.
        """
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        zero = np.zeros(self.n)
        dgravity_dq = np.array(pin.computeGeneralizedGravityDerivatives(self.model, self._data, q))
        result = np.empty((self.n, self.n))
        for column in range(self.n):
            unit = np.zeros(self.n)
            unit[column] = 1.0
            dtau_dq, _, _ = pin.computeRNEADerivatives(self.model, self._data, q, zero, unit)
            result[:, column] = (np.array(dtau_dq) - dgravity_dq) @ v
        return result

    def kinetic_energy(self, q: FloatArray, v: FloatArray) -> float:
        """½ q̇ᵀ D(q) q̇ [J]."""
        return float(
            pin.computeKineticEnergy(
                self.model, self._data, np.asarray(q, dtype=float), np.asarray(v, dtype=float)
            )
        )

    def potential_energy(self, q: FloatArray) -> float:
        """Gravitational potential energy [J] (zero at the base's height)."""
        return float(
            pin.computePotentialEnergy(self.model, self._data, np.asarray(q, dtype=float))
        )

    def end_effector_position(self, q: FloatArray) -> FloatArray:
        """World position [m] of the end-effector frame's origin, ``(3,)``."""
        pin.framesForwardKinematics(self.model, self._data, np.asarray(q, dtype=float))
        return np.array(self._data.oMf[self._ee_frame_id].translation)

    def sample_configuration(self, rng: np.random.Generator, bound: float = math.pi) -> FloatArray:
        """A uniform random configuration within the joint limits, clipped to ±``bound``.

        Joints whose URDF gives no usable range (lower >= upper, as when ``<limit>`` is
        absent) are drawn in ±``bound``.
        """
        low = np.maximum(self.lower_limits, -bound)
        high = np.minimum(self.upper_limits, bound)
        unset = low >= high
        low[unset], high[unset] = -bound, bound
        return rng.uniform(low, high)

    def __repr__(self) -> str:
        return f"ArmModel({self.name!r}, n={self.n}, urdf={str(self.source.urdf)!r})"
