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

import io
import math
import numbers
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import (
    ConfigError,
    ModelError,
    PerturbationError,
    UnknownRobotError,
    UrdfError,
    did_you_mean,
    listing,
)

FloatArray = np.ndarray

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: A link on a fixed joint with at most this mass [kg] is a frame marker (e.g. so101's
#: 1e-9 kg ``gripper_frame_link``): accepted whatever its inertia, its dynamics negligible.
NEGLIGIBLE_MASS = 1e-6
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
        urdf_filename: A file of the loader's folder to use instead of its own.
    """

    name: str
    loader: str
    locked_joints: tuple[str, ...]
    end_effector: str
    description: str
    urdf_filename: str | None = None  # overrides the loader's file (see "ur3")


def _entry(
    name: str, description: str, locked: tuple[str, ...] = (), loader: str | None = None
) -> RobotEntry:
    """An arm whose end effector is the model's last frame (``end_effector = ""``)."""
    return RobotEntry(name, loader or name, locked, "", description)


#: Every fixed-base serial arm of example-robot-data that the toolkit runs, by name.
#: Locking rule: a gripper that is a mechanism of its own (fingers, a jaw on a separate
#: joint) is locked at q = 0, so the arm's joints are the chain from the base to the flange;
#: the SO-100/101 jaw stays as their 6th joint (their URDFs give the jaw's joint and link one
#: name, which Pinocchio's model reduction cannot lock). Mimic joints are always locked.
#: Continuous joints become unbounded revolute ones (kinova, bravo7).
ROBOTS: dict[str, RobotEntry] = {
    entry.name: entry
    for entry in (
        RobotEntry("ur5", "ur5", (), "tool0", "Universal Robots UR5, 6 DOF"),
        # example-robot-data's own "ur3" loader points at ur5_robot.urdf (4.x): use the UR3's.
        RobotEntry("ur3", "ur3", (), "", "Universal Robots UR3, 6 DOF", "ur3_robot.urdf"),
        _entry("ur10", "Universal Robots UR10, 6 DOF"),
        _entry("ur3_limited", "UR3 with reduced joint ranges, 6 DOF"),
        _entry("ur5_limited", "UR5 with reduced joint ranges, 6 DOF"),
        _entry("ur10_limited", "UR10 with reduced joint ranges, 6 DOF"),
        _entry("ur3_gripper", "UR3 with a gripper link, 6 DOF"),
        _entry("ur5_gripper", "UR5 with a gripper link, 6 DOF"),
        RobotEntry(
            "panda",
            "panda",
            ("panda_finger_joint1", "panda_finger_joint2"),
            "panda_hand_tcp",
            "Franka Emika Panda, 7 DOF (fingers locked)",
        ),
        _entry("kinova", "Kinova Jaco2 j2s6s200, 6 DOF"),
        _entry("bravo7", "Blueprint Lab Bravo 7, no end effector, 6 DOF", (), "bravo7_no_ee"),
        _entry(
            "bravo7_gripper",
            "Blueprint Lab Bravo 7, 6 DOF (fingers locked)",
            ("bravo_finger1_joint", "bravo_finger2_joint"),
        ),
        _entry("so100", "SO-100 arm, 6 DOF (the jaw is joint 6)"),
        _entry("so101", "SO-101 arm, 6 DOF (the jaw is joint 6)"),
        _entry("z1", "Unitree Z1, 6 DOF (gripper locked)", ("jointGripper",)),
        _entry("xarm7", "UFACTORY xArm 7, 7 DOF"),
        RobotEntry(
            "double_pendulum", "double_pendulum", (), "link2", "example-robot-data double pendulum"
        ),
        _entry("double_pendulum_simple", "example-robot-data double pendulum, simple geometry"),
        _entry("double_pendulum_continuous", "example-robot-data double pendulum, continuous"),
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
            f"unknown robot {name!r}{did_you_mean(name, ROBOTS)}; expected one of "
            f"{', '.join(sorted(ROBOTS))}",
            field="robot",
        )
    import example_robot_data as erd
    from example_robot_data.robots_loader import getModelPath

    loader = erd.ROBOTS[entry.loader]
    filename = entry.urdf_filename or loader.urdf_filename
    subpath = str(Path(loader.path) / loader.urdf_subpath / filename)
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


def frame_named(
    model: pin.Model, name: str, *, field: str, owner: str, moving_for: str | None = None
) -> int:
    """The id of the Pinocchio frame ``name`` of ``model``.

    Args:
        field: The key to blame in the error.
        owner: How the message names the model ("the plant", "arm2dof").
        moving_for: When given, the frame must move with a joint, and this says why
            ("a payload there moves nothing").

    Raises:
        ConfigError: no such frame (the closest one named), or a base frame where a moving
            one is needed.
    """
    names = [str(frame.name) for frame in model.frames]
    moving = [str(frame.name) for frame in model.frames if frame.parentJoint > 0]
    candidates = names if moving_for is None else moving
    if name not in names:
        raise ConfigError(
            f"{owner} has no frame {name!r}{did_you_mean(name, candidates)}; it has "
            f"{listing(candidates, 6)}",
            field=field,
            value=name,
        )
    frame_id = int(model.getFrameId(name))
    if moving_for is not None and model.frames[frame_id].parentJoint == 0:
        raise ConfigError(
            f"frame {name!r} is fixed to the base: {moving_for}; expected one of "
            f"{listing(moving, 6)}",
            field=field,
            value=name,
        )
    return frame_id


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
        if joint.find("mimic") is not None and kind != "fixed" and name not in locked_joints:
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
                    f"moved by joint {name!r}, it has no <inertial>",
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
        if mass < 0.0 or (mass <= NEGLIGIBLE_MASS and link_name in moved):
            raise UrdfError(f"mass must be > 0, got {mass}", source=path, field=f"{where} <mass>")
        origin = inertial.find("origin")
        if origin is not None:
            _floats(origin.get("xyz"), 3, f"{where} <origin> xyz", path, "0 0 0")
            _floats(origin.get("rpy"), 3, f"{where} <origin> rpy", path, "0 0 0")
        inertia_element = inertial.find("inertia")
        if inertia_element is None:
            raise UrdfError("missing <inertia>", source=path, field=where)
        if mass <= NEGLIGIBLE_MASS:  # a massless frame link (fixed joint): nothing to check
            continue
        check_inertia(
            inertia_matrix(inertia_element, f"{where} <inertia>", path), f"{where} <inertia>", path
        )


def load_urdf_robot(source: Path | ET.Element, path: Path) -> Any:
    """The URDF read by yourdfpy (no meshes, no scene graph): the toolkit's one reader of
    parameters, and the tree that :mod:`pdrbf_pin.urdf_tools` writes perturbed files from.

    ``source`` is the file, or the already parsed (and validated) tree of ``path``. Checked
    first with :func:`parse_urdf`, so that a missing or malformed file gets its one-line
    error.

    Raises:
        UrdfError: missing or malformed file, or one yourdfpy cannot read.
    """
    import yourdfpy

    if isinstance(source, Path):
        parse_urdf(source)
        data: str | io.BytesIO = str(source)
    else:
        data = io.BytesIO(ET.tostring(source, encoding="utf-8"))
    try:
        return yourdfpy.URDF.load(
            data,
            build_scene_graph=False,
            load_meshes=False,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
            # Identity: keep package:// and relative mesh paths as written (yourdfpy's default
            # handler would write absolute paths of this machine into the output).
            filename_handler=yourdfpy.filename_handler_null,
        )
    except Exception as exc:  # yourdfpy raises bare Exceptions of several kinds
        raise UrdfError(f"yourdfpy cannot read the file ({exc})", source=path) from None


def urdf_parameters(robot: Any) -> dict[str, float]:
    """Every perturbable parameter of a URDF read by :func:`load_urdf_robot` (its ``.robot``),
    by flat name (see :mod:`pdrbf_pin.urdf_tools`): per link with an ``<inertial>``, mass
    [kg], centre of mass ``com_x/y/z`` [m] and the six inertia moments [kg·m²], in file
    order; then per joint, damping [N·m·s/rad] and Coulomb friction [N·m] (moving joints)
    and ``origin_x/y/z`` [m]."""
    values: dict[str, float] = {}
    for link in robot.links:
        if link.inertial is None:
            continue
        inertial = link.inertial
        values[f"{link.name}.mass"] = float(inertial.mass)
        for axis, coordinate in zip("xyz", inertial.origin[:3, 3], strict=True):
            values[f"{link.name}.com_{axis}"] = float(coordinate)
        for param, (row, column) in zip(_INERTIA_PARAMS, _INERTIA_INDEX, strict=True):
            values[f"{link.name}.{param}"] = float(inertial.inertia[row, column])
    for joint in robot.joints:
        if joint.type != "fixed":
            dynamics = joint.dynamics
            values[f"{joint.name}.damping"] = float(dynamics.damping or 0.0) if dynamics else 0.0
            values[f"{joint.name}.friction"] = float(dynamics.friction or 0.0) if dynamics else 0.0
        for axis, coordinate in zip("xyz", _joint_origin(joint)[:3, 3], strict=True):
            values[f"{joint.name}.origin_{axis}"] = float(coordinate)
    return values


def _joint_origin(joint: Any) -> FloatArray:
    """A yourdfpy joint's ``<origin>`` as a 4×4 homogeneous transform (identity where
    absent)."""
    return np.asarray(joint.origin) if joint.origin is not None else np.eye(4)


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


# ----------------------------------------------------------------------------- perturbation parts
#
# Pinocchio's URDF parser turns a URDF tree into one body per actuated joint (plus the
# universe): the inertia of the link an actuated joint moves, and of every link welded to it
# by fixed joints, is summed into ``model.inertias[joint]`` (each expressed in the joint frame,
# with ``<inertial><origin rpy>`` applied as R I Rᵀ); a fixed joint becomes a FIXED_JOINT
# frame (carrying its child link's inertia) and every link a BODY frame; the joint placement
# of an actuated joint is the placement of its parent link's frame times the joint's
# ``<origin>``. ``buildReducedModel`` then treats a locked joint like a fixed one at q = 0
# (its FIXED_JOINT frame carries the inertia of the whole locked body). Only the per-body sums
# survive in the model, so an ArmModel keeps the per-link values it was built from (read from
# the same parsed URDF tree) and recomputes the sums, placements and frames from them.

_INERTIA_PARAMS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_INERTIA_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
#: Slack, relative to each quantity's magnitude, when checking that a description
#: reproduces the pin.Model it is said to describe.
DESCRIPTION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class _LinkPart:
    """A URDF link as a part of a Pinocchio body.

    Attributes:
        name: Link name.
        inertial: Whether the link has an ``<inertial>`` (else it adds nothing).
        rotation: Rotation of ``<inertial><origin rpy>`` (the inertia is given in that
            frame), ``None`` where the rpy is zero.
        moved: Moved directly by an actuated joint (its mass must stay > 0).
        frame: Id of its BODY frame in the model.
    """

    name: str
    inertial: bool
    rotation: FloatArray | None
    moved: bool
    frame: int


@dataclass(frozen=True)
class _JointPart:
    """A URDF joint as Pinocchio keeps it.

    Attributes:
        name: Joint name.
        kind: ``"actuated"`` (a joint of the model), ``"fixed"`` or ``"locked"`` (a
            FIXED_JOINT frame; a locked joint is held at zero).
        parent: Parent link.
        child: Child link.
        rotation: Rotation of ``<origin rpy>`` (kept by perturbations).
        joint_id: Joint index in the model (actuated joints), else 0.
        idx_v: Index in the velocity vector (actuated joints), else -1.
        frame: Id of its FIXED_JOINT frame (fixed and locked joints), else -1.
    """

    name: str
    kind: str
    parent: str
    child: str
    rotation: FloatArray
    joint_id: int
    idx_v: int
    frame: int


@dataclass(frozen=True)
class _Description:
    """What perturbations keep of the URDF tree a pin.Model was built from.

    Attributes:
        root: Root link.
        links: Every link, in file order.
        joints: Every joint, parents before children.
        keys: The flat parameter names, in the order of ``urdf_tools.read_parameters``.
        njoints: ``model.njoints``.
    """

    root: str
    links: tuple[_LinkPart, ...]
    joints: tuple[_JointPart, ...]
    keys: tuple[str, ...]
    njoints: int

    def link_frame(self, name: str) -> int:
        for link in self.links:
            if link.name == name:
                return link.frame
        raise KeyError(name)  # pragma: no cover - joints name defined links


@dataclass(frozen=True)
class _Derived:
    """The parts of a pin.Model that a description and its values determine."""

    inertias: list[pin.Inertia]
    placements: dict[int, pin.SE3]
    frames: list[tuple[int, pin.SE3, pin.Inertia | None]]
    damping: dict[int, float]
    friction: dict[int, float]


def _describe(
    robot: Any, model: pin.Model, path: Path, locked_joints: Sequence[str]
) -> tuple[_Description, dict[str, float]]:
    """The description of ``model``, built from the (validated) URDF as yourdfpy read it
    (``robot``: :func:`load_urdf_robot`'s ``.robot``), and its parameters by flat name
    (:func:`urdf_parameters`).

    Raises:
        ModelError: the model lacks a joint or frame that the URDF implies.
    """
    values = urdf_parameters(robot)
    kinds: dict[str, str] = {}
    parent_joint: dict[str, str] = {}
    children: dict[str, list[Any]] = {}
    for joint in robot.joints:
        name = str(joint.name)
        kinds[name] = (
            "fixed"
            if joint.type == "fixed"
            else ("locked" if name in locked_joints else "actuated")
        )
        parent_joint[str(joint.child)] = name
        children.setdefault(str(joint.parent), []).append(joint)

    links: list[_LinkPart] = []
    for link in robot.links:
        name = str(link.name)
        if not model.existFrame(name, pin.FrameType.BODY):
            raise ModelError(f"the model has no body frame {name!r}", source=path)
        rotation: FloatArray | None = None
        if link.inertial is not None:
            turned = np.asarray(link.inertial.origin)[:3, :3]
            if not np.array_equal(turned, np.eye(3)):  # <inertial><origin rpy> is not zero
                rotation = np.array(turned, dtype=float)
        moved = kinds.get(parent_joint.get(name, ""), "") == "actuated"
        frame = int(model.getFrameId(name, pin.FrameType.BODY))
        links.append(_LinkPart(name, link.inertial is not None, rotation, moved, frame))

    roots = [link.name for link in links if link.name not in parent_joint]
    if len(roots) != 1:
        raise ModelError(f"expected one root link, found {roots}", source=path)
    joints: list[_JointPart] = []
    pending = [roots[0]]
    while pending:
        link_name = pending.pop(0)
        for element in children.get(link_name, []):
            name = str(element.name)
            kind = kinds[name]
            joint_id, idx_v, frame = 0, -1, -1
            if kind == "actuated":
                if not model.existJointName(name):
                    raise ModelError(f"the model has no joint {name!r}", source=path)
                joint_id = int(model.getJointId(name))
                idx_v = int(model.idx_vs[joint_id])
            else:
                if not model.existFrame(name, pin.FrameType.FIXED_JOINT):
                    raise ModelError(f"the model has no fixed-joint frame {name!r}", source=path)
                frame = int(model.getFrameId(name, pin.FrameType.FIXED_JOINT))
            joints.append(
                _JointPart(
                    name,
                    kind,
                    link_name,
                    str(element.child),
                    np.array(_joint_origin(element)[:3, :3], dtype=float),
                    joint_id,
                    idx_v,
                    frame,
                )
            )
            pending.append(str(element.child))
    description = _Description(
        root=roots[0],
        links=tuple(links),
        joints=tuple(joints),
        keys=tuple(values),
        njoints=int(model.njoints),
    )
    return description, values


def _link_inertia(values: Mapping[str, float], link: _LinkPart) -> pin.Inertia:
    """The spatial inertia of ``link`` in its own frame (Pinocchio's URDF conversion)."""
    name = link.name
    tensor = np.empty((3, 3))
    for param, (row, column) in zip(_INERTIA_PARAMS, _INERTIA_INDEX, strict=True):
        tensor[row, column] = tensor[column, row] = values[f"{name}.{param}"]
    com = np.array([values[f"{name}.com_x"], values[f"{name}.com_y"], values[f"{name}.com_z"]])
    rotation = link.rotation
    if rotation is not None:
        tensor = rotation @ tensor @ rotation.T
    return pin.Inertia(values[f"{name}.mass"], com, tensor)


def _derive(description: _Description, values: Mapping[str, float]) -> _Derived:
    """Body inertias, joint placements, frames, damping and friction from per-link values."""
    identity = pin.SE3.Identity()
    # Placement of every link in the frame of the model joint that carries it (``support``);
    # ``unlocked_*``: the same in the model before locking (locked joints carry bodies there).
    placement: dict[str, pin.SE3] = {description.root: identity}
    support: dict[str, int] = {description.root: 0}
    unlocked_placement: dict[str, pin.SE3] = {description.root: identity}
    unlocked_body: dict[str, str] = {description.root: ""}
    joint_placements: dict[int, pin.SE3] = {}
    damping: dict[int, float] = {}
    friction: dict[int, float] = {}
    for joint in description.joints:
        name = joint.name
        origin = pin.SE3(
            joint.rotation,
            np.array(
                [
                    values[f"{name}.origin_x"],
                    values[f"{name}.origin_y"],
                    values[f"{name}.origin_z"],
                ]
            ),
        )
        above = placement[joint.parent] * origin
        child = joint.child
        if joint.kind == "actuated":
            joint_placements[joint.joint_id] = above
            placement[child] = identity
            support[child] = joint.joint_id
            damping[joint.idx_v] = values[f"{name}.damping"]
            friction[joint.idx_v] = values[f"{name}.friction"]
        else:
            placement[child] = above
            support[child] = support[joint.parent]
        if joint.kind == "fixed":
            unlocked_placement[child] = unlocked_placement[joint.parent] * origin
            unlocked_body[child] = unlocked_body[joint.parent]
        else:
            unlocked_placement[child] = identity
            unlocked_body[child] = name

    inertias = [pin.Inertia.Zero() for _ in range(description.njoints)]
    own: dict[str, pin.Inertia] = {}
    locked: dict[str, pin.Inertia] = {
        joint.name: pin.Inertia.Zero() for joint in description.joints if joint.kind == "locked"
    }
    for link in description.links:
        if not link.inertial:
            continue
        inertia = _link_inertia(values, link)
        own[link.name] = inertia
        body = support[link.name]
        inertias[body] = inertias[body] + placement[link.name].act(inertia)
        carrier = unlocked_body[link.name]
        if carrier in locked:
            locked[carrier] = locked[carrier] + unlocked_placement[link.name].act(inertia)

    frames: list[tuple[int, pin.SE3, pin.Inertia | None]] = []
    for link in description.links:
        root_inertia = own.get(link.name, pin.Inertia.Zero())
        frames.append(
            (
                link.frame,
                placement[link.name],
                root_inertia if link.name == description.root else None,
            )
        )
    for joint in description.joints:
        if joint.kind == "fixed":
            frames.append(
                (joint.frame, placement[joint.child], own.get(joint.child, pin.Inertia.Zero()))
            )
        elif joint.kind == "locked":
            frames.append((joint.frame, placement[joint.child], locked[joint.name]))
    return _Derived(inertias, joint_placements, frames, damping, friction)


def _write(model: pin.Model, derived: _Derived) -> None:
    """Set the derived parts of ``model`` (in place: call it on a copy)."""
    for index, inertia in enumerate(derived.inertias):
        model.inertias[index] = inertia
    for index, joint_placement in derived.placements.items():
        model.jointPlacements[index] = joint_placement
    for index, frame_placement, frame_inertia in derived.frames:
        frame = model.frames[index]
        frame.placement = frame_placement
        if frame_inertia is not None:
            frame.inertia = frame_inertia
    damping = np.array(model.damping, dtype=float)
    friction = np.array(model.friction, dtype=float)
    for index, value in derived.damping.items():
        damping[index] = value
    for index, value in derived.friction.items():
        friction[index] = value
    model.damping = damping
    model.friction = friction
    if hasattr(model, "lowerDryFrictionLimit"):  # Pinocchio >= 4: friction is the upper bound
        model.lowerDryFrictionLimit = -friction


def _mismatch(model: pin.Model, derived: _Derived) -> str | None:
    """The first part of ``model`` that ``derived`` does not reproduce, or ``None``."""

    def differ(actual: FloatArray, expected: FloatArray) -> bool:
        scale = 1.0 + float(np.abs(expected).max(initial=0.0))
        return bool(np.abs(actual - expected).max(initial=0.0) > DESCRIPTION_TOLERANCE * scale)

    if model.njoints != len(derived.inertias):
        return f"{model.njoints} joints, expected {len(derived.inertias)}"
    for index, inertia in enumerate(derived.inertias):
        if differ(np.array(model.inertias[index].matrix()), np.array(inertia.matrix())):
            return f"inertia of body {model.names[index]!r}"
    for index, joint_placement in derived.placements.items():
        if differ(
            np.array(model.jointPlacements[index].homogeneous),
            np.array(joint_placement.homogeneous),
        ):
            return f"placement of joint {model.names[index]!r}"
    for index, frame_placement, frame_inertia in derived.frames:
        frame = model.frames[index]
        if differ(np.array(frame.placement.homogeneous), np.array(frame_placement.homogeneous)):
            return f"placement of frame {frame.name!r}"
        if frame_inertia is not None and differ(
            np.array(frame.inertia.matrix()), np.array(frame_inertia.matrix())
        ):
            return f"inertia of frame {frame.name!r}"
    for label, vector, expected in (
        ("damping", model.damping, derived.damping),
        ("friction", model.friction, derived.friction),
    ):
        for index, value in expected.items():
            if differ(np.array([vector[index]]), np.array([value])):
                return f"{label} of velocity {index}"
    return None


def _unknown_parameter(key: str, known: Sequence[str], source: str) -> PerturbationError:
    """The error for a flat name that is not a parameter (``urdf_tools._check_keys`` style)."""
    element = key.rsplit(".", 1)[0] if "." in key else key
    elements = sorted({name.rsplit(".", 1)[0] for name in known})
    if element not in elements:
        return PerturbationError(
            f"unknown link or joint {element!r}; expected one of {', '.join(elements)}",
            source=source,
            field=key,
        )
    params = [name.rsplit(".", 1)[1] for name in known if name.rsplit(".", 1)[0] == element]
    return PerturbationError(
        f"unknown parameter; {element!r} has {', '.join(params)}", source=source, field=key
    )


def _check_physical(
    description: _Description,
    values: Mapping[str, float],
    updates: Mapping[str, float],
    source: str,
) -> None:
    """Raise :class:`ModelError` unless the links and joints that ``updates`` touch stay
    physical under ``values`` (the rules of :func:`validate_urdf`, with :func:`check_inertia`)."""
    touched: dict[str, list[str]] = {}
    for key, value in updates.items():
        element, param = key.rsplit(".", 1)
        if param in _INERTIA_PARAMS or param == "mass":
            touched.setdefault(element, []).append(key)
        elif param in ("damping", "friction") and value < 0.0:
            raise ModelError(f"{param} must be >= 0, got {value!r}", source=source, field=key)
    if not touched:
        return
    names: list[str] = []
    tensors: list[FloatArray] = []
    for link in description.links:
        if link.name not in touched:
            continue
        mass = values[f"{link.name}.mass"]
        if mass < 0.0 or (mass == 0.0 and link.moved):
            raise ModelError(
                f"mass must be > 0, got {mass!r}", source=source, field=f"{link.name}.mass"
            )
        if mass == 0.0:
            continue  # a massless frame, as validate_urdf allows
        tensor = np.empty((3, 3))
        for param, (row, column) in zip(_INERTIA_PARAMS, _INERTIA_INDEX, strict=True):
            tensor[row, column] = tensor[column, row] = values[f"{link.name}.{param}"]
        names.append(link.name)
        tensors.append(tensor)
    if not tensors:
        return
    # One batched eigen-decomposition screens every link; check_inertia alone decides (and
    # words the error) for any link near or past the limits.
    moments = np.linalg.eigvalsh(np.array(tensors))
    slack = 1e-6 * np.abs(moments).max(axis=1)
    doubtful = (moments[:, 0] <= slack) | (
        2.0 * moments[:, 2] >= moments.sum(axis=1) * (1.0 + TRIANGLE_TOLERANCE) - slack
    )
    for index in np.flatnonzero(doubtful):
        name = names[index]
        try:
            check_inertia(tensors[index], f"link {name!r} inertia", source)
        except UrdfError as exc:
            given = ", ".join(f"{key}={updates[key]!r}" for key in touched[name])
            raise ModelError(exc.message, source=source, field=given) from None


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

    def __init__(
        self,
        model: pin.Model,
        source: RobotSource,
        end_effector: str | None = None,
        *,
        name: str | None = None,
    ):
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
        self._name = name
        # Per-link URDF values the model is made of (see "perturbation parts" above): from
        # the tree from_urdf parsed, set by perturbed, else read from source.urdf, when first
        # needed.
        self._tree: ET.Element | None = None
        self._description: _Description | None = None
        self._values: dict[str, float] | None = None
        self._checked = False
        self._perturbation: dict[str, float] = {}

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
        arm = cls(model, source, end_effector)
        arm._tree = root  # described on first use: the very tree the model was built from
        return arm

    @classmethod
    def from_robot(cls, name: str, *, locked_joints: Sequence[str] = ()) -> ArmModel:
        """Load an example-robot-data robot by name (see :data:`ROBOTS`); ``locked_joints``
        are locked at zero besides the registry's own (its grippers)."""
        source, entry = robot_source(name)
        return cls.from_urdf(
            source.urdf,
            locked_joints=(*source.locked_joints, *locked_joints),
            package_dirs=source.package_dirs,
            end_effector=entry.end_effector or None,
            robot=name,
        )

    @classmethod
    def load(
        cls,
        *,
        urdf: str | Path | None = None,
        robot: str | None = None,
        locked_joints: Sequence[str] = (),
        package_dirs: Sequence[str | Path] = (),
    ) -> ArmModel:
        """Load from exactly one of a URDF path or an example-robot-data name, with
        ``locked_joints`` held at zero (e.g. a gripper's mimic joints); ``package_dirs``
        resolve a URDF's ``package://`` meshes (a named robot brings its own)."""
        if (urdf is None) == (robot is None):
            raise ModelError("give exactly one of a URDF path or a robot name")
        if urdf is not None:
            return cls.from_urdf(urdf, locked_joints=locked_joints, package_dirs=package_dirs)
        if package_dirs:
            raise ModelError("package_dirs apply to a URDF file; a named robot brings its own")
        return cls.from_robot(str(robot), locked_joints=locked_joints)

    # -- description ------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom)."""
        return int(self.model.nv)

    @property
    def name(self) -> str:
        return self._name or self.source.robot or str(self.model.name)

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
    def speed_limits(self) -> FloatArray:
        """The URDF's speed limits [rad/s], ``(n,)``; +inf where a joint gives none (0 or not
        finite)."""
        urdf = np.array(self.model.velocityLimit, dtype=float)
        return np.where(np.isfinite(urdf) & (urdf > 0.0), urdf, np.inf)

    @property
    def position_range(self) -> FloatArray:
        """The URDF's joint ranges [rad], ``(2, n)``: lower, upper; ±inf where a joint gives
        none (not finite, or lower >= upper)."""
        lower, upper = self.lower_limits, self.upper_limits
        usable = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
        return np.array([np.where(usable, lower, -np.inf), np.where(usable, upper, np.inf)])

    @property
    def effort_limits(self) -> FloatArray:
        """The URDF's effort limits [N·m], ``(n,)``; +inf where a joint gives none (0 or not
        finite)."""
        urdf = np.array(self.model.effortLimit, dtype=float)
        return np.where(np.isfinite(urdf) & (urdf > 0.0), urdf, np.inf)

    @property
    def B(self) -> FloatArray:
        """Viscous damping matrix ``diag(b)`` [N·m·s/rad], ``(n, n)``, from the URDF."""
        return np.diag(self.damping)

    def new_data(self) -> pin.Data:
        """A fresh ``pinocchio.Data`` for a caller that runs its own loop."""
        return self.model.createData()

    # -- physical parameters ----------------------------------------------------------------

    @property
    def perturbation(self) -> dict[str, float]:
        """The values, by flat name, set on top of :attr:`source` by :meth:`perturbed` (empty
        for an arm loaded from its file): ``source.urdf`` with these values is this plant."""
        return dict(self._perturbation)

    def parameters(self) -> dict[str, float]:
        """The perturbable parameters by the flat names of ``urdf_tools.read_parameters``
        (``link.mass``, ``link.com_x``.., ``link.ixx``.., ``joint.damping``,
        ``joint.friction``, ``joint.origin_x/y/z``), in its order, for the model as it is.

        Joint values are read from the pin.Model (damping, friction, joint placements and
        fixed-joint frames). The model holds only per-body sums of link inertias (links
        welded by fixed or locked joints are merged) and the rotated tensor R I Rᵀ, so link
        values come from the per-link values the model was built from (taken once from the
        URDF tree that :meth:`from_urdf` parsed, checked against the model, kept in step by
        :meth:`perturbed`). Damping and friction of locked joints, which the model lacks,
        come from there too.

        Raises:
            ModelError: the model is not the one its source URDF describes.
        """
        description, values = self._components()
        model = self.model
        read = dict(values)
        for joint in description.joints:
            name = joint.name
            if joint.kind == "actuated":
                read[f"{name}.damping"] = float(model.damping[joint.idx_v])
                read[f"{name}.friction"] = float(model.friction[joint.idx_v])
                child_placement = model.jointPlacements[joint.joint_id]
            else:
                child_placement = model.frames[joint.frame].placement
            parent_placement = model.frames[description.link_frame(joint.parent)].placement
            origin = parent_placement.actInv(child_placement).translation
            for axis, coordinate in zip("xyz", origin, strict=True):
                read[f"{name}.origin_{axis}"] = float(coordinate)
        return {key: read[key] for key in description.keys}

    def perturbed(self, values: Mapping[str, float], *, name: str | None = None) -> ArmModel:
        """A new arm whose pin.Model is a copy of this one's with ``values`` set.

        ``values`` are absolute, by the flat names of :meth:`parameters`: link mass, COM and
        rotational inertia (in the link's inertial frame, as in ``<inertial>``), joint damping
        and friction, and the translation of joint origins (their rotation is kept). Links
        merged into one Pinocchio body (through fixed or locked joints) have the body's
        inertia recomputed from its links, and moving a fixed joint's origin moves everything
        welded beyond it (frames, inertias, the next joint's placement). The result equals
        ``ArmModel.from_urdf`` of the URDF that ``urdf_tools.perturb_urdf`` writes, to
        rounding. Damping and friction of locked joints are recorded but act on nothing.

        The new arm keeps :attr:`source` (the unperturbed file), locked joints, package dirs
        and end effector; :attr:`perturbation` records what was set. No state is shared with
        this arm.

        Args:
            values: Flat name → new value (units of the parameter).
            name: Name of the new arm; default ``"<name> (perturbed)"``.

        Raises:
            PerturbationError: an unknown link, joint or parameter (listing the valid ones).
            ModelError: a value that is not a finite number or not physical (mass <= 0 of a
                moved link, negative mass, damping or friction, an inertia that is not
                positive-definite or breaks the triangle inequality), or a model that is not
                the one its source URDF describes.
        """
        description, current = self._components()
        source = self.name
        known = set(description.keys)
        updates: dict[str, float] = {}
        for key, value in values.items():
            if key not in known:
                raise _unknown_parameter(key, description.keys, source)
            number = isinstance(value, float) or (
                isinstance(value, numbers.Real) and not isinstance(value, bool)
            )
            if not number or not math.isfinite(value):
                raise ModelError(
                    f"expected a finite number, got {value!r}", source=source, field=key
                )
            updates[key] = float(value)
        merged = {**current, **updates}
        _check_physical(description, merged, updates, source)
        model = self.model.copy()
        _write(model, _derive(description, merged))
        arm = type(self)(
            model,
            self.source,
            self.end_effector,
            name=name if name is not None else f"{self.name} (perturbed)",
        )
        arm._description = description  # immutable, shared
        arm._values = merged
        arm._checked = True
        arm._perturbation = {**self._perturbation, **updates}
        return arm

    def _components(self) -> tuple[_Description, dict[str, float]]:
        """The description and per-link values of this model, checked once against it."""
        if self._description is None or self._values is None:
            path = self.source.urdf
            root = self._tree
            if root is None:
                root = parse_urdf(path)
                validate_urdf(root, path, self.source.locked_joints)
            robot = load_urdf_robot(root, path).robot
            self._description, self._values = _describe(
                robot, self.model, path, self.source.locked_joints
            )
            self._tree = None
        if not self._checked:
            problem = _mismatch(self.model, _derive(self._description, self._values))
            if problem is not None:
                raise ModelError(
                    f"the model does not match its URDF ({problem} differs): "
                    "cannot read or perturb its parameters",
                    source=self.source.urdf,
                )
            self._checked = True
        return self._description, self._values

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
