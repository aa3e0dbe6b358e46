"""ArmModel.perturbed (in memory) against the URDF route (urdf_tools.perturb_urdf + from_urdf).

The URDF route is the reference: a perturbed file, parsed again by Pinocchio (which merges the
links welded by fixed joints into one body, and by ``buildReducedModel`` the links behind
locked joints). The in-memory plant must be the same plant to rounding.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from pdrbf_pin.errors import ModelError, PerturbationError
from pdrbf_pin.model import ArmModel
from pdrbf_pin.urdf_tools import Perturbation, RandomPerturbation, perturb_urdf, read_parameters

REPO = Path(__file__).resolve().parent.parent
PAPER_URDF = REPO / "urdf" / "arm2dof.urdf"
TABLE7_URDF = REPO / "urdf" / "arm2dof_table7.urdf"
#: Relative tolerance (to the largest entry of each compared quantity) for dynamics.
RTOL = 1e-10
#: Relative tolerance (to max(1, |value|)) for flat parameters.
PARAM_TOL = 1e-12
STATES = 8
DRAWS = 3

# A tree that exercises what the example arms do not: <inertial><origin rpy>, joint origin rpy,
# chains of fixed joints merging massive links (into the universe and into a moving body), a
# continuous joint, an unaligned prismatic joint, locked joints with links welded behind them,
# and a fixed branch carrying the end effector.
TREE_URDF = """<?xml version="1.0"?>
<robot name="tree">
  <link name="base"/>
  <joint name="mount" type="fixed">
    <parent link="base"/><child link="pedestal"/>
    <origin xyz="0.1 0 0.2" rpy="0 0 0.3"/>
  </joint>
  <link name="pedestal">
    <inertial>
      <origin xyz="0 0.01 0.05" rpy="0.1 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="pedestal"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.1 -0.2 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/>
    <dynamics damping="0.1" friction="0.05"/>
  </joint>
  <link name="l1">
    <inertial>
      <origin xyz="0.1 0.02 -0.03" rpy="0.4 0.2 -0.1"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.0015" izz="0.025"/>
    </inertial>
  </link>
  <joint name="weld1" type="fixed">
    <parent link="l1"/><child link="l1b"/>
    <origin xyz="0.3 0.05 0" rpy="0 0.5 0"/>
  </joint>
  <link name="l1b">
    <inertial>
      <origin xyz="0.05 0 0.01" rpy="-0.3 0.1 0.6"/>
      <mass value="0.8"/>
      <inertia ixx="0.004" ixy="0.0002" ixz="0" iyy="0.005" iyz="-0.0003" izz="0.006"/>
    </inertial>
  </link>
  <joint name="weld2" type="fixed">
    <parent link="l1b"/><child link="l1c"/>
    <origin xyz="0.1 0 0.02" rpy="0.2 0 0"/>
  </joint>
  <link name="l1c">
    <inertial>
      <origin xyz="0.02 0.01 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0015"/>
    </inertial>
  </link>
  <joint name="j2" type="continuous">
    <parent link="l1c"/><child link="l2"/>
    <origin xyz="0.05 0 0" rpy="0 0 0.7"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.2"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0.3 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.003" ixy="0" ixz="0.0004" iyy="0.02" iyz="0" izz="0.021"/>
    </inertial>
  </link>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0.3 0.1 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-0.2" upper="0.2" effort="100" velocity="1"/>
    <dynamics damping="0.3" friction="0.1"/>
  </joint>
  <link name="l3">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0.2"/>
      <mass value="0.9"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/>
    </inertial>
  </link>
  <joint name="grip" type="revolute">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.1 0.02 0.03" rpy="0 0.3 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/>
    <dynamics damping="0.4"/>
  </joint>
  <link name="l4">
    <inertial>
      <origin xyz="0.01 0 0.02" rpy="0.5 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0006"/>
    </inertial>
  </link>
  <joint name="grip_weld" type="fixed">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0.03 0 0" rpy="0 0 0.4"/>
  </joint>
  <link name="l5">
    <inertial>
      <origin xyz="0 0.01 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.00012" iyz="0" izz="0.00015"/>
    </inertial>
  </link>
  <joint name="grip_weld2" type="fixed">
    <parent link="l5"/><child link="l5b"/>
    <origin xyz="0.02 0.01 0" rpy="0.3 0 0"/>
  </joint>
  <link name="l5b">
    <inertial>
      <origin xyz="0.01 0 0" rpy="0 0.1 0"/>
      <mass value="0.07"/>
      <inertia ixx="0.00005" ixy="0" ixz="0" iyy="0.00006" iyz="0" izz="0.00007"/>
    </inertial>
  </link>
  <joint name="side" type="fixed">
    <parent link="l3"/><child link="l3s"/>
    <origin xyz="0 0.1 0" rpy="0.2 0 0"/>
  </joint>
  <link name="l3s">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="l3s"/><child link="l6"/>
    <origin xyz="0 0.05 0.01" rpy="0 0 0.1"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="0.1"/>
  </joint>
  <link name="l6">
    <inertial>
      <origin xyz="0 0.01 0" rpy="0 0.2 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.00003"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/><child link="tool"/>
    <origin xyz="0.2 0 0" rpy="0 0 0.2"/>
  </joint>
  <link name="tool"/>
</robot>
"""
TREE_LOCKED = ("grip", "slide")


def _load(name: str, tmp_path_factory: pytest.TempPathFactory) -> ArmModel:
    if name == "paper":
        return ArmModel.from_urdf(PAPER_URDF)
    if name == "tree":
        path = tmp_path_factory.mktemp("tree") / "tree.urdf"
        path.write_text(TREE_URDF, encoding="utf-8")
        return ArmModel.from_urdf(path, locked_joints=TREE_LOCKED, end_effector="tool")
    return ArmModel.from_robot(name)


@pytest.fixture(scope="module")
def arms(tmp_path_factory: pytest.TempPathFactory) -> dict[str, ArmModel]:
    return {name: _load(name, tmp_path_factory) for name in ("paper", "ur5", "panda", "tree")}


def _urdf_route(arm: ArmModel, values: dict[str, float], path: Path) -> ArmModel:
    perturb_urdf(arm.source.urdf, path, Perturbation(values))
    return ArmModel.from_urdf(
        path,
        locked_joints=arm.source.locked_joints,
        package_dirs=arm.source.package_dirs,
        end_effector=arm.end_effector,
    )


def _close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = float(np.abs(expected).max(initial=0.0))
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=RTOL * scale, err_msg=what)


def _assert_same_plant(actual: ArmModel, expected: ArmModel, seed: int) -> None:
    assert actual.joint_names == expected.joint_names
    assert actual.end_effector == expected.end_effector
    _close(actual.damping, expected.damping, "damping")
    _close(actual.B, expected.B, "B")
    _close(actual.model.friction, expected.model.friction, "friction")
    if hasattr(expected.model, "lowerDryFrictionLimit"):
        _close(
            actual.model.lowerDryFrictionLimit,
            expected.model.lowerDryFrictionLimit,
            "lower dry friction",
        )
    rng = np.random.default_rng(seed)
    for _ in range(STATES):
        q = expected.sample_configuration(rng)
        v = rng.uniform(-2.0, 2.0, expected.n)
        tau = rng.uniform(-10.0, 10.0, expected.n)
        _close(actual.mass_matrix(q), expected.mass_matrix(q), f"D(q) at {q}")
        _close(actual.gravity(q), expected.gravity(q), f"G(q) at {q}")
        _close(
            actual.forward_dynamics(q, v, tau),
            expected.forward_dynamics(q, v, tau),
            f"ABA at {q}",
        )
        _close(
            actual.end_effector_position(q),
            expected.end_effector_position(q),
            f"end effector at {q}",
        )
    # The parts of the model themselves, by name (frame order may differ between the files).
    model, reference = actual.model, expected.model
    assert model.njoints == reference.njoints
    for index in range(reference.njoints):
        name = reference.names[index]
        mine = model.getJointId(name)
        _close(model.inertias[mine].matrix(), reference.inertias[index].matrix(), name)
        _close(
            model.jointPlacements[mine].homogeneous,
            reference.jointPlacements[index].homogeneous,
            name,
        )
    assert model.nframes == reference.nframes
    for frame in reference.frames:
        mine = model.frames[model.getFrameId(frame.name, frame.type)]
        assert mine.parentJoint == model.getJointId(reference.names[frame.parentJoint])
        _close(mine.placement.homogeneous, frame.placement.homogeneous, f"frame {frame.name}")
        _close(mine.inertia.matrix(), frame.inertia.matrix(), f"frame {frame.name} inertia")


def _assert_same_parameters(actual: dict[str, float], expected: dict[str, float]) -> None:
    assert list(actual) == list(expected)
    for key, value in expected.items():
        assert abs(actual[key] - value) <= PARAM_TOL * max(1.0, abs(value)), key


def _snapshot(arm: ArmModel) -> dict[str, Any]:
    model = arm.model
    return {
        "inertias": [np.array(inertia.matrix()) for inertia in model.inertias],
        "placements": [np.array(placement.homogeneous) for placement in model.jointPlacements],
        "frames": [
            (frame.name, np.array(frame.placement.homogeneous), np.array(frame.inertia.matrix()))
            for frame in model.frames
        ],
        "damping": np.array(model.damping),
        "friction": np.array(model.friction),
        "arm damping": arm.damping.copy(),
        "parameters": arm.parameters(),
    }


def _assert_same_snapshot(after: dict[str, Any], before: dict[str, Any]) -> None:
    assert after.keys() == before.keys()
    for key in before:
        if key == "parameters":
            assert after[key] == before[key]
        elif key == "frames":
            for (name_a, placement_a, inertia_a), (name_b, placement_b, inertia_b) in zip(
                after[key], before[key], strict=True
            ):
                assert name_a == name_b
                np.testing.assert_array_equal(placement_a, placement_b)
                np.testing.assert_array_equal(inertia_a, inertia_b)
        else:
            np.testing.assert_array_equal(np.asarray(after[key]), np.asarray(before[key]), key)


# ----------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("name", ["paper", "ur5", "panda", "tree"])
def test_parameters_equal_read_parameters(arms, name):
    arm = arms[name]
    _assert_same_parameters(arm.parameters(), read_parameters(arm.source.urdf))


# ----------------------------------------------------------------------------- against URDFs


@pytest.mark.parametrize("name", ["paper", "ur5", "panda", "tree"])
@pytest.mark.parametrize("draw", range(DRAWS))
def test_random_perturbation_equals_the_urdf_route(arms, name, draw, tmp_path):
    arm = arms[name]
    rng = np.random.default_rng(1000 * draw + 7)
    values = RandomPerturbation(0.2, include_lengths=True).sample(
        read_parameters(arm.source.urdf), rng
    )
    path = tmp_path / "perturbed.urdf"
    expected = _urdf_route(arm, values, path)
    actual = arm.perturbed(values)
    _assert_same_plant(actual, expected, seed=draw)
    _assert_same_parameters(actual.parameters(), read_parameters(path))
    assert actual.perturbation == values


@pytest.mark.parametrize(
    ("name", "values"),
    [
        # A link merged into joint 7's body through two fixed joints (Panda's hand).
        ("panda", {"panda_hand.mass": 1.4, "panda_hand.com_z": 0.05, "panda_hand.izz": 0.002}),
        # A fixed joint's origin: link8, the hand, the fingers and the TCP move with it.
        ("panda", {"panda_joint8.origin_z": 0.2, "panda_joint8.origin_x": 0.01}),
        # A locked joint's origin and a link behind it.
        ("panda", {"panda_finger_joint1.origin_z": 0.07, "panda_leftfinger.mass": 0.05}),
        # The end-effector frame alone.
        ("panda", {"panda_hand_tcp_joint.origin_z": 0.15}),
        # The paper's L2: a fixed joint to a link without inertia.
        ("paper", {"tool_joint.origin_x": 0.8, "joint2.origin_x": 1.2}),
        # Massive links welded to the universe and to a moving body, behind rotated origins.
        ("tree", {"pedestal.mass": 3.0, "l1b.com_y": 0.04, "l1b.ixy": 0.0004}),
        ("tree", {"weld1.origin_x": 0.35, "weld2.origin_z": -0.01, "mount.origin_y": 0.05}),
        # Behind locked joints, and a fixed joint behind a locked one.
        ("tree", {"grip.origin_y": 0.0, "grip_weld.origin_x": 0.05, "l5.mass": 0.3}),
        ("tree", {"grip_weld.origin_z": 0.01, "l5b.mass": 0.1, "l5b.com_x": 0.02}),
        ("tree", {"slide.origin_z": 0.02, "l6.com_y": 0.02, "side.origin_y": 0.12}),
        ("tree", {"j1.friction": 0.2, "j2.damping": 0.5, "j3.origin_x": 0.45}),
    ],
)
def test_targeted_perturbation_equals_the_urdf_route(arms, name, values, tmp_path):
    arm = arms[name]
    path = tmp_path / "perturbed.urdf"
    expected = _urdf_route(arm, values, path)
    actual = arm.perturbed(values)
    _assert_same_plant(actual, expected, seed=11)
    _assert_same_parameters(actual.parameters(), read_parameters(path))


def test_merged_body_is_recomputed_from_its_links(arms):
    arm = arms["panda"]
    body = arm.model.getJointId("panda_joint7")  # link7 + link8 + hand + fingers
    nominal = arm.parameters()
    perturbed = arm.perturbed({"panda_hand.mass": 2.0})
    others = sum(
        nominal[f"{link}.mass"]
        for link in ("panda_link7", "panda_link8", "panda_leftfinger", "panda_rightfinger")
    )
    assert perturbed.model.inertias[body].mass == pytest.approx(others + 2.0, rel=1e-14)
    assert arm.model.inertias[body].mass == pytest.approx(
        others + nominal["panda_hand.mass"], rel=1e-14
    )


def test_moving_a_fixed_joint_moves_the_end_effector(arms):
    arm = arms["panda"]
    shift = 0.1
    moved = arm.perturbed(
        {"panda_joint8.origin_z": arm.parameters()["panda_joint8.origin_z"] + shift}
    )
    data = arm.new_data()
    link7 = arm.model.getFrameId("panda_link7")
    rng = np.random.default_rng(8)
    for _ in range(STATES):
        q = arm.sample_configuration(rng)
        pin.framesForwardKinematics(arm.model, data, q)
        along_z7 = shift * np.array(data.oMf[link7].rotation)[:, 2]
        np.testing.assert_allclose(
            moved.end_effector_position(q) - arm.end_effector_position(q), along_z7, atol=1e-12
        )


def test_own_parameters_give_the_same_plant(arms):
    for arm in arms.values():  # UR5's massless frames keep mass 0
        _assert_same_plant(arm.perturbed(arm.parameters()), arm, seed=3)
        _assert_same_plant(arm.perturbed({}), arm, seed=4)


def test_chained_perturbations_compose(arms):
    arm = arms["tree"]
    first = {"l1.mass": 1.7, "weld1.origin_x": 0.33}
    second = {"l1.mass": 1.9, "l4.com_x": 0.02}
    chained = arm.perturbed(first).perturbed(second)
    _assert_same_plant(chained, arm.perturbed({**first, **second}), seed=5)
    assert chained.perturbation == {**first, **second}


# ----------------------------------------------------------------------------- bookkeeping


def test_keeps_source_and_names_the_copy(arms):
    arm = arms["panda"]
    perturbed = arm.perturbed({"panda_link3.mass": 3.5})
    assert perturbed.source == arm.source
    assert perturbed.source.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert perturbed.end_effector == arm.end_effector == "panda_hand_tcp"
    assert perturbed.name == "panda (perturbed)"
    assert arm.name == "panda"
    assert arm.perturbation == {}
    assert arm.perturbed({}, name="sample 3").name == "sample 3"
    assert arms["paper"].perturbed({}).name == "arm2dof (perturbed)"


def test_original_is_unchanged_and_nothing_is_shared(arms):
    arm = arms["tree"]
    before = _snapshot(arm)
    values = RandomPerturbation(0.2, include_lengths=True).sample(
        arm.parameters(), np.random.default_rng(2)
    )
    perturbed = arm.perturbed(values)
    _assert_same_snapshot(_snapshot(arm), before)
    assert perturbed.model is not arm.model
    # Writing into the copy leaves the original alone.
    perturbed.model.inertias[1] = pin.Inertia.Random()
    perturbed.model.jointPlacements[2] = pin.SE3.Random()
    perturbed.model.frames[perturbed.model.getFrameId("tool")].placement = pin.SE3.Random()
    perturbed.model.damping[0] = 9.0
    _assert_same_snapshot(_snapshot(arm), before)


def test_a_model_without_a_recorded_description_reads_its_source(arms):
    arm = arms["paper"]
    bare = ArmModel(arm.model.copy(), arm.source, arm.end_effector)
    _assert_same_parameters(bare.parameters(), read_parameters(PAPER_URDF))
    _assert_same_plant(
        bare.perturbed({"link2.mass": 1.3}), arm.perturbed({"link2.mass": 1.3}), seed=6
    )


def test_a_model_that_is_not_its_source_is_refused(arms):
    other = ArmModel.from_urdf(TABLE7_URDF)
    impostor = ArmModel(other.model.copy(), arms["paper"].source)
    with pytest.raises(ModelError, match=r"does not match its URDF \(inertia of body 'joint1'"):
        impostor.perturbed({"link1.mass": 1.1})
    with pytest.raises(ModelError, match="does not match its URDF"):
        impostor.parameters()


# ----------------------------------------------------------------------------- invalid values


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"link1.mass": -1.0}, r"link1\.mass: mass must be > 0, got -1\.0"),
        ({"link2.mass": 0.0}, r"link2\.mass: mass must be > 0, got 0\.0"),
        (
            {"link1.izz": 0.5},
            r"link1\.izz=0\.5: inertia violates the triangle inequality of principal moments",
        ),
        (
            {"link1.ixx": 0.01, "link1.iyy": 0.001},
            r"link1\.ixx=0\.01, link1\.iyy=0\.001: inertia violates the triangle inequality",
        ),
        ({"link2.ixx": -0.002}, r"link2\.ixx=-0\.002: inertia is not positive-definite"),
        ({"link1.ixy": 0.05}, r"link1\.ixy=0\.05: inertia is not positive-definite"),
        ({"joint1.damping": -0.1}, r"joint1\.damping: damping must be >= 0, got -0\.1"),
        ({"joint2.friction": -1.0}, r"joint2\.friction: friction must be >= 0, got -1\.0"),
        ({"link1.com_x": float("nan")}, r"link1\.com_x: expected a finite number, got nan"),
        ({"joint2.origin_x": float("inf")}, r"joint2\.origin_x: expected a finite number"),
        ({"link1.mass": True}, r"link1\.mass: expected a finite number, got True"),
        ({"link1.mass": "2"}, r"link1\.mass: expected a finite number, got '2'"),
    ],
)
def test_unphysical_values_raise(arms, values, match):
    arm = arms["paper"]
    before = _snapshot(arm)
    with pytest.raises(ModelError, match=match):
        arm.perturbed(values)
    _assert_same_snapshot(_snapshot(arm), before)


def test_a_massless_frame_may_stay_massless_but_not_go_negative(arms):
    arm = arms["ur5"]
    arm.perturbed({"ee_link.mass": 0.0})
    with pytest.raises(ModelError, match=r"ee_link\.mass: mass must be > 0, got -0\.1"):
        arm.perturbed({"ee_link.mass": -0.1})


@pytest.mark.parametrize(
    ("key", "match"),
    [
        (
            "link9.mass",
            r"link9\.mass: unknown link or joint 'link9'; "
            r"expected one of joint1, joint2, link1, link2, tool_joint",
        ),
        ("link1.length", r"unknown parameter; 'link1' has mass, com_x, com_y, com_z, ixx"),
        ("tool_joint.damping", r"unknown parameter; 'tool_joint' has origin_x, origin_y"),
        ("base_link.mass", r"unknown link or joint 'base_link'"),
        ("mass", r"unknown link or joint 'mass'"),
    ],
)
def test_unknown_names_raise(arms, key, match):
    with pytest.raises(PerturbationError, match=match):
        arms["paper"].perturbed({key: 1.0})
