"""The `pdrbf` command for the foundation: verify skew, perturb, robots; bad input exits 2."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from conftest import PAPER_URDF, REPO, TABLE7_URDF, pdrbf

from pdrbf_pin.cli import main


def test_verify_skew_json_paper_arm():
    result = pdrbf(
        "verify",
        "skew",
        "--urdf",
        str(PAPER_URDF),
        "--samples",
        "20",
        "--json",
        "--demo-counterexample",
    )
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert payload["pinocchio"]["passed"] is True
    assert payload["pinocchio"]["quadratic"] < 1e-6
    assert payload["counterexample"]["passed"] is False


def test_verify_skew_ur5_text():
    result = pdrbf("verify", "skew", "--robot", "ur5", "--samples", "10")
    assert result.returncode == 0
    assert "PASS" in result.stdout
    assert "max ‖Ḋ-(C+Cᵀ)‖/‖Ḋ‖" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["verify", "skew", "--samples", "0"], "samples: expected at least 1 sample, got 0"),
        (["verify", "skew", "--robot", "r2d2"], "robot: unknown robot 'r2d2'"),
        (["verify", "skew", "--urdf", "missing.urdf"], "missing.urdf: file not found"),
        (
            ["perturb", str(PAPER_URDF), "--out", "x.urdf", "--set", "link9.mass=2"],
            "unknown link or joint 'link9'",
        ),
        (
            ["perturb", str(PAPER_URDF), "--out", "x.urdf", "--set", "link1.mass=heavy"],
            "link1.mass: expected a number",
        ),
        (
            ["perturb", str(PAPER_URDF), "--out", "x.urdf", "--set", "link1.mass=inf"],
            "expected a finite number",
        ),
        (
            ["perturb", str(PAPER_URDF), "--out", "d", "--random", "1.5"],
            r"random: expected a fraction in (0, 1)",
        ),
        (
            ["perturb", str(PAPER_URDF), "--out", "d", "--random", "0.1", "--count", "0"],
            "expected a count >= 1",
        ),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, args, message):
    result = pdrbf(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.urdf").exists()
    assert not (tmp_path / "d").exists()


def test_perturb_spec_regenerates_table7(tmp_path):
    out = tmp_path / "t7.urdf"
    result = CliRunner().invoke(
        main,
        [
            "perturb",
            "--spec",
            str(REPO / "experiments/perturbations/table7.toml"),
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert out.read_text() == TABLE7_URDF.read_text()


def test_perturb_random_writes_manifest(tmp_path):
    out = tmp_path / "samples"
    result = CliRunner().invoke(
        main,
        [
            "perturb",
            str(PAPER_URDF),
            "--out",
            str(out),
            "--random",
            "0.2",
            "--count",
            "3",
            "--seed",
            "5",
        ],
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        ".pdrbf-results.json",
        "arm2dof_0000.urdf",
        "arm2dof_0001.urdf",
        "arm2dof_0002.urdf",
        "manifest.csv",
        "manifest.json",
    ]


def test_robots_lists_names():
    result = CliRunner().invoke(main, ["robots"])
    assert result.exit_code == 0
    assert {"ur5", "panda", "double_pendulum"} <= {
        line.split()[0] for line in result.output.splitlines()
    }
