"""Perturbed URDFs: every requested value is what Pinocchio sees, and stays physical."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_URDF, REPO, TABLE7_URDF

from pdrbf_pin._io import OutputExistsError
from pdrbf_pin.errors import PerturbationError, UrdfError
from pdrbf_pin.model import ArmModel, robot_source
from pdrbf_pin.urdf_tools import (
    Perturbation,
    PerturbationSpec,
    RandomPerturbation,
    perturb_random,
    perturb_urdf,
    read_parameters,
)

SPEC = REPO / "experiments" / "perturbations" / "table7.toml"


def pinocchio_view(arm: ArmModel) -> dict[str, float]:
    """The flat parameters as Pinocchio holds them, for the paper's 2-link layout."""
    model = arm.model
    values: dict[str, float] = {}
    entries = {
        "ixx": (0, 0),
        "ixy": (0, 1),
        "ixz": (0, 2),
        "iyy": (1, 1),
        "iyz": (1, 2),
        "izz": (2, 2),
    }
    for joint_id, (link, joint) in enumerate([("link1", "joint1"), ("link2", "joint2")], start=1):
        inertia = model.inertias[joint_id]
        values[f"{link}.mass"] = inertia.mass
        for axis, coordinate in zip("xyz", inertia.lever, strict=True):
            values[f"{link}.com_{axis}"] = coordinate
        for name, (row, column) in entries.items():
            values[f"{link}.{name}"] = inertia.inertia[row, column]
        values[f"{joint}.damping"] = model.damping[joint_id - 1]
        for axis, coordinate in zip(
            "xyz", model.jointPlacements[joint_id].translation, strict=True
        ):
            values[f"{joint}.origin_{axis}"] = coordinate
    tool = model.frames[model.getFrameId("tool")].placement.translation
    for axis, coordinate in zip("xyz", tool, strict=True):
        values[f"tool_joint.origin_{axis}"] = coordinate
    return values


def test_table7_file_is_a_fresh_regeneration(tmp_path):
    fresh = tmp_path / "table7.urdf"
    PerturbationSpec.load(SPEC).write(fresh)
    assert fresh.read_text() == TABLE7_URDF.read_text()


def test_table7_values_reach_pinocchio(table7_arm):
    seen = pinocchio_view(table7_arm)
    expected = PerturbationSpec.load(SPEC).perturbation.values
    for key, value in expected.items():
        assert seen[key] == pytest.approx(value, abs=1e-12), key


def test_overrides_and_scales(tmp_path):
    out = tmp_path / "p.urdf"
    perturbation = Perturbation.from_tables(
        {"link2": {"mass": 2.5}, "joint2": {"origin_x": 0.8}},
        {"link1": {"mass": 1.5, "iyy": 1.1}, "joint1": {"damping": 2.0}},
    )
    perturb_urdf(PAPER_URDF, out, perturbation)
    seen = pinocchio_view(ArmModel.from_urdf(out))
    assert seen["link2.mass"] == pytest.approx(2.5)
    assert seen["joint2.origin_x"] == pytest.approx(0.8)
    assert seen["link1.mass"] == pytest.approx(1.5)
    assert seen["link1.iyy"] == pytest.approx(0.022)
    assert seen["joint1.damping"] == pytest.approx(0.1)


def test_random_samples_reach_pinocchio_and_stay_physical(tmp_path):
    out = tmp_path / "random"
    rows = perturb_random(
        PAPER_URDF, out, RandomPerturbation(0.5, include_lengths=True), count=8, seed=3
    )
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["count"] == 8
    assert (out / "manifest.csv").read_text().count("\n") == 9
    nominal = read_parameters(PAPER_URDF)
    for row in rows:
        arm = ArmModel.from_urdf(out / row["file"])  # validation: PD, triangle inequality
        seen = pinocchio_view(arm)
        sampled = [key for key in row if key not in ("sample", "file")]
        assert set(sampled) <= set(seen)
        for key in sampled:  # every requested value is what Pinocchio sees
            assert seen[key] == pytest.approx(row[key], rel=1e-12, abs=1e-15), key
            if nominal[key] != 0.0:
                assert abs(row[key] / nominal[key] - 1) <= 0.5 + 1e-12, key
        for joint_id in (1, 2):
            moments = np.linalg.eigvalsh(arm.model.inertias[joint_id].inertia)
            assert moments.min() > 0
            assert 2 * moments.max() <= moments.sum() * (1 + 1e-9)


def test_random_is_reproducible(tmp_path):
    first = perturb_random(PAPER_URDF, tmp_path / "a", RandomPerturbation(0.3), count=3, seed=11)
    second = perturb_random(PAPER_URDF, tmp_path / "b", RandomPerturbation(0.3), count=3, seed=11)
    assert first == second


def test_package_mesh_paths_survive(tmp_path):
    source, _ = robot_source("ur5")
    out = tmp_path / "ur5.urdf"
    perturb_urdf(source.urdf, out, Perturbation.from_tables({"shoulder_link": {"mass": 4.0}}))
    text = out.read_text()
    assert 'filename="package://' in text
    arm = ArmModel.from_urdf(out, package_dirs=source.package_dirs)
    assert arm.model.inertias[1].mass == pytest.approx(4.0)


def test_unknown_element(tmp_path):
    with pytest.raises(PerturbationError, match=r"set link9\.mass: unknown link or joint 'link9'"):
        perturb_urdf(
            PAPER_URDF, tmp_path / "x.urdf", Perturbation.from_tables({"link9": {"mass": 1.0}})
        )
    assert not (tmp_path / "x.urdf").exists()


def test_unknown_parameter(tmp_path):
    with pytest.raises(
        PerturbationError, match=r"set link1\.colour: unknown parameter; 'link1' has com_x"
    ):
        perturb_urdf(
            PAPER_URDF, tmp_path / "x.urdf", Perturbation.from_tables({"link1": {"colour": 1.0}})
        )


@pytest.mark.parametrize("value", [float("nan"), "heavy", True])
def test_non_numeric_values(value):
    with pytest.raises(PerturbationError, match=r"set link1\.mass: expected a (finite )?number"):
        Perturbation.from_tables({"link1": {"mass": value}})


def test_invalid_result_is_not_written(tmp_path):
    out = tmp_path / "x.urdf"
    out.write_text("precious")
    with pytest.raises(UrdfError, match="mass must be > 0"):
        perturb_urdf(PAPER_URDF, out, Perturbation.from_tables({"link1": {"mass": -1.0}}))
    assert out.read_text() == "precious"


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.1])
def test_random_fraction_range(fraction):
    with pytest.raises(PerturbationError, match=r"random: expected a fraction in \(0, 1\)"):
        RandomPerturbation(fraction)


def test_random_refuses_a_directory_it_did_not_write(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match=r"is a directory pdrbf did not write"):
        perturb_random(PAPER_URDF, tmp_path, RandomPerturbation(0.1), count=1, seed=0)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    rows = perturb_random(
        PAPER_URDF, tmp_path, RandomPerturbation(0.1), count=1, seed=0, force=True
    )
    assert (tmp_path / rows[0]["file"]).is_file()
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_an_invalid_perturbation_names_the_input_not_the_output(tmp_path):
    """The values given for the input are what is wrong: the line names the input file."""
    from pdrbf_pin.urdf_tools import Perturbation, perturb_urdf

    out = tmp_path / "out.urdf"
    with pytest.raises(
        UrdfError, match=r"^.*arm2dof\.urdf: link 'link2' <inertial> <mass>: mass must be > 0"
    ):
        perturb_urdf(PAPER_URDF, out, Perturbation({"link2.mass": -1.0}, {}))
    assert not out.exists()
