"""Bad robot descriptions: one clear error naming the file and the element."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import PAPER_URDF

from pdrbf_pin.errors import ModelError, UnknownRobotError, UrdfError
from pdrbf_pin.model import ArmModel


def _variant(tmp_path: Path, old: str, new: str, count: int = 1) -> Path:
    text = PAPER_URDF.read_text()
    assert old in text
    path = tmp_path / "variant.urdf"
    path.write_text(text.replace(old, new, count))
    return path


def test_missing_file(tmp_path):
    with pytest.raises(UrdfError, match=r"nope\.urdf: file not found"):
        ArmModel.from_urdf(tmp_path / "nope.urdf")


def test_malformed_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UrdfError, match=r"broken\.urdf: malformed XML \(mismatched tag: line 1"):
        ArmModel.from_urdf(path)


def test_not_a_robot(tmp_path):
    path = tmp_path / "other.urdf"
    path.write_text("<sdf/>")
    with pytest.raises(UrdfError, match="root element is <sdf>, expected <robot>"):
        ArmModel.from_urdf(path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            '<mass value="1.0"/>',
            '<mass value="-1.0"/>',
            r"link 'link1' <inertial> <mass>: mass must be > 0, got -1\.0",
        ),
        (
            '<mass value="1.0"/>',
            '<mass value="0"/>',
            r"link 'link1' <inertial> <mass>: mass must be > 0",
        ),
        (
            '<mass value="1.0"/>',
            '<mass value="heavy"/>',
            r"link 'link1' <inertial> <mass>: expected a number, got 'heavy'",
        ),
        (
            '<mass value="1.0"/>',
            '<mass value="nan"/>',
            r"link 'link1' <inertial> <mass>: expected finite values, got 'nan'",
        ),
        (
            'ixx="0.002"',
            'ixx="-0.002"',
            r"link 'link1' <inertial> <inertia>: inertia is not positive-definite",
        ),
        (
            'ixx="0.002"',
            'ixx="0.05"',
            r"link 'link1' <inertial> <inertia>: inertia violates the triangle inequality",
        ),
        (
            'type="revolute"',
            'type="floating"',
            r"joint 'joint1': type 'floating' is not supported",
        ),
        ('type="revolute"', 'type="planar"', r"joint 'joint1': type 'planar' is not supported"),
        (
            '<axis xyz="0 -1 0"/>',
            '<axis xyz="0 -1 0"/><mimic joint="joint2"/>',
            r"joint 'joint1': mimic joints are not supported",
        ),
        ('damping="0.05"', 'damping="-0.05"', r"joint 'joint1' <dynamics>: damping must be >= 0"),
        (
            '<origin xyz="1.0 0 0" rpy="0 0 0"/>',
            '<origin xyz="1.0 0 inf" rpy="0 0 0"/>',
            r"joint 'joint2' <origin> xyz: expected finite values",
        ),
    ],
)
def test_invalid_values(tmp_path, old, new, message):
    with pytest.raises(UrdfError, match=r"variant\.urdf: " + message):
        ArmModel.from_urdf(_variant(tmp_path, old, new))


def test_moving_link_without_inertial(tmp_path):
    text = PAPER_URDF.read_text()
    start = text.index("<inertial>", text.index('<link name="link2">'))
    end = text.index("</inertial>", start) + len("</inertial>")
    path = tmp_path / "noinertial.urdf"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(
        UrdfError, match=r": link 'link2': moved by joint 'joint2', it has no <inertial>$"
    ):
        ArmModel.from_urdf(path)


def test_branching_tree_is_not_a_serial_arm(tmp_path):
    text = PAPER_URDF.read_text()
    branch = """
  <joint name="joint3" type="revolute">
    <parent link="link1"/><child link="link3"/>
    <axis xyz="0 -1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <link name="link3"><inertial><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
</robot>"""
    path = tmp_path / "tree.urdf"
    path.write_text(text.replace("</robot>", branch))
    with pytest.raises(ModelError, match="only serial chains are supported"):
        ArmModel.from_urdf(path)


def test_continuous_joints_become_unbounded_revolute(tmp_path):
    arm = ArmModel.from_urdf(_variant(tmp_path, 'type="revolute"', 'type="continuous"'))
    assert arm.n == 2
    assert arm.upper_limits[0] >= 1e9


def test_unknown_robot():
    with pytest.raises(
        UnknownRobotError,
        match=r"unknown robot 'r2d2'; expected one of bravo7, bravo7_gripper, double_pendulum, ",
    ):
        ArmModel.from_robot("r2d2")


def test_load_requires_exactly_one_source():
    with pytest.raises(ModelError, match="exactly one"):
        ArmModel.load()


def test_a_misspelt_robot_gets_a_did_you_mean():
    with pytest.raises(
        UnknownRobotError, match=r"unknown robot 'ur55' \(did you mean 'ur5'\?\); expected"
    ):
        ArmModel.from_robot("ur55")


def test_a_wrong_count_blames_the_field_that_has_it():
    from pdrbf_pin.errors import ConfigError
    from pdrbf_pin.experiments import Experiment

    step = Path(__file__).resolve().parent.parent / "experiments" / "paper" / "step.toml"
    with pytest.raises(
        ConfigError,
        match=r"step\.toml: reference\.amplitude: expected 2 values \(one per joint\), got 3: \[0\.1, 0\.2, 0\.3\]",
    ):
        Experiment.load(step, ["reference.amplitude=[0.1, 0.2, 0.3]"]).build()
    with pytest.raises(
        ConfigError,
        match=r"nominal: the plant \(robot 'ur5'\) has 6 joints but the nominal model \(urdf '.*arm2dof\.urdf'\) has 2: .* set nominal\.robot \(or nominal\.urdf\) to the plant's too",
    ):
        Experiment.load(step, ['plant.robot="ur5"']).build()
