"""Warnings on the terminal: one line per controller and kind, in ``--json``, and ``--strict``
turning them into exit 2 with nothing written (pdrbf_pin.run_warnings)."""

from __future__ import annotations

import json

import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.run_warnings import (
    KINDS,
    TUNING_GENERATIONS,
    RunWarning,
    run_warnings,
    setup_warnings,
    tuning_warnings,
)
from pdrbf_pin.tuning import budget_for, plan, search_centre

STEP = REPO / "experiments" / "paper" / "step.toml"
GENERIC = REPO / "experiments" / "generic" / "sinusoid.toml"
#: The step amplitudes typed in degrees, saturation off: the case a new user hit.
DEGREES = ("--set", "reference.amplitude=[30, 17]", "--set", "actuators.saturation=false")


def kinds(warnings: list[RunWarning]) -> list[tuple[str | None, str]]:
    return [(warning.controller, warning.kind) for warning in warnings]


def test_the_paper_experiments_give_no_warning():
    for name in ("step", "sinusoid", "disturbance", "uncertainty"):
        setup = Experiment.load(REPO / "experiments" / "paper" / f"{name}.toml").build()
        assert setup_warnings(setup) == [], name


def test_a_step_after_the_end_is_named_with_its_field():
    setup = Experiment.load(STEP, ["duration=2.0"]).build()
    (warning,) = setup_warnings(setup)
    assert warning.kind == "after-end"
    assert warning.controller is None
    assert "joint2's step at t = 5 s (reference.step_time)" in warning.message
    assert "the run ends at t = 2 s (duration)" in warning.message
    disturbance = Experiment.load(REPO / "experiments" / "paper" / "disturbance.toml")
    (late,) = setup_warnings(disturbance.with_overrides(["duration=6.0"]).build())
    assert "the disturbance at t = 8 s (disturbance.time)" in late.message
    assert "joint2's step" not in late.message  # at 5 s, inside the 6 s run


def test_a_spring_in_a_list_of_disturbances_starting_after_the_end():
    springs = Experiment.load(REPO / "experiments" / "examples" / "spring_disturbance.toml")
    two = [
        'disturbance=[{kind = "step", time = 0.5, amplitude = [0.1, 0.0]}, '
        '{kind = "spring", frame = "tool", stiffness = 20.0, start = 4.0}]'
    ]
    (late,) = setup_warnings(springs.with_overrides(two).build())
    assert late.kind == "after-end"
    assert "the disturbance at t = 4 s (disturbance[1].start)" in late.message
    assert "disturbance[0]" not in late.message  # the step at 0.5 s is inside the 3 s run


def test_the_start_outside_the_joint_range():
    setup = Experiment.load(
        GENERIC, ["plant.robot=kinova", "nominal.robot=kinova", "duration=0.1"]
    ).build()
    # The reference (a sinusoid around q = 0) is outside the same three ranges.
    warning, *reference = setup_warnings(setup)
    assert [item.kind for item in reference] == ["reference-limit"] * 3
    assert reference[0].message == (
        "reference needs 0.113 rad at joint 'j2s6s200_joint_2' at t = 0.00 s; its range is "
        "[0.82, 5.46] rad"
    )
    assert warning.kind == "start-range"
    assert warning.message.startswith("the initial state is outside the range of 3 joints: ")
    assert "j2s6s200_joint_2 (q = 0 rad, range [0.8203, 5.463])" in warning.message


def test_friction_that_is_not_simulated_names_the_switch():
    overrides = ["duration=6.0", "plant.set.joint1.friction=2.0"]
    (warning,) = setup_warnings(Experiment.load(STEP, overrides).build())
    assert warning.kind == "friction-off"
    assert "at joint1 (up to 2 N·m)" in warning.message
    assert "set actuators.friction = true" in warning.message
    simulated = Experiment.load(STEP, [*overrides, "actuators.friction=true"]).build()
    assert setup_warnings(simulated) == []


def test_limits_exceeded_one_warning_per_controller_and_kind():
    overrides = ["reference.amplitude=[30, 17]", "actuators.saturation=false", "duration=1.0"]
    run = run_experiment(Experiment.load(STEP, overrides))
    warnings = run_warnings(run)
    expected = [
        (name, kind)
        for name in ("pdg", "pdg_rbfnn")
        for kind in ("torque-limit", "joint-range", "joint-speed")
    ]
    assert kinds(warnings) == expected
    torque = warnings[0].message
    assert "worst joint1: 1514 N·m, 7.57× its 200 N·m, from t = 0 s" in torque
    assert "saturation is off (actuators.saturation)" in torque
    # Saturated, the torque is what the actuators give: no torque warning, the rest stay.
    on = [overrides[0], "actuators.saturation=true", overrides[2]]
    saturated = run_warnings(run_experiment(Experiment.load(STEP, on)))
    assert ("pdg", "torque-limit") not in kinds(saturated)
    assert ("pdg", "joint-range") in kinds(saturated)


def test_a_small_tuning_budget_names_the_bounds_searched():
    setup = Experiment.load(STEP, ["duration=0.3"]).build()
    centre = search_centre(setup, "pdg_rbfnn", ["kp", "kd"])
    population, generations = plan(12, 4)
    (warning,) = tuning_warnings("pdg_rbfnn", 12, centre, 5.0, population, generations)
    assert warning.kind == "tuning-budget"
    assert warning.controller == "pdg_rbfnn"
    assert warning.message.startswith("--budget 12 allows 1 generation of a population of 6")
    assert f"fewer than {TUNING_GENERATIONS}; --budget 264 gives {TUNING_GENERATIONS}" in (
        warning.message
    )
    kp = centre["kp"][0]
    assert f"kp in [{kp / 5:.3g}, {kp * 5:.3g}]" in warning.message
    assert budget_for(TUNING_GENERATIONS, 4) == 264
    enough = plan(264, 4)
    assert enough[1] == TUNING_GENERATIONS
    assert tuning_warnings("pdg_rbfnn", 264, centre, 5.0, *enough) == []


def test_every_kind_is_documented():
    assert set(KINDS) == {
        "torque-limit",
        "joint-range",
        "joint-speed",
        "start-range",
        "friction-off",
        "after-end",
        "event-timing",
        "tuning-budget",
        "reference-limit",
    }


# ---------------------------------------------------------------------------- the CLI


def test_run_prints_each_warning_once_on_stderr_and_in_json(tmp_path):
    result = pdrbf(
        "run", str(STEP), *DEGREES, "--set", "duration=2.0", "--no-figures", "--json",
        "--out", "r", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("pdrbf: warning: ")]
    # after-end, the reference's range at joint 1 (joint 2 steps after the end), then 3
    # kinds × 2 controllers
    assert len(lines) == 8, result.stderr
    assert lines[0].endswith("[after-end]")
    assert lines[1] == (
        "pdrbf: warning: reference needs 30 rad at joint 'joint1' at t = 0.00 s; its range is "
        "[-3.14, 3.14] rad [reference-limit]"
    )
    assert lines[2].startswith("pdrbf: warning: pdg: the torque demand exceeded")
    payload = json.loads(result.stdout)
    assert [(w["controller"], w["kind"]) for w in payload["warnings"]] == [
        (None, "after-end"),
        (None, "reference-limit"),
        *[
            (name, kind)
            for name in ("pdg", "pdg_rbfnn")
            for kind in ("torque-limit", "joint-range", "joint-speed")
        ],
    ]
    assert (tmp_path / "r" / "metrics.json").is_file()


def test_strict_refuses_before_running_and_writes_nothing(tmp_path):
    result = pdrbf(
        "run", str(STEP), "--set", "duration=2.0", "--strict", "--out", "r", cwd=tmp_path
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines[-1] == (
        "pdrbf: error: --strict: 1 warning (above); nothing was run or written"
    ), result.stderr
    assert lines[0].startswith("pdrbf: warning: joint2's step at t = 5 s")
    assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_strict_refuses_a_reference_beyond_the_limits_before_running(tmp_path):
    result = pdrbf(
        "run", str(STEP), *DEGREES, "--set", "duration=0.5", "--set", "reference.step_time=0",
        "--no-figures", "--strict", "--out", "r", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2
    warnings = [line for line in result.stderr.splitlines() if "pdrbf: warning:" in line]
    assert [line.endswith("[reference-limit]") for line in warnings] == [True, True]
    assert result.stderr.strip().splitlines()[-1] == (
        "pdrbf: error: --strict: 2 warnings (above); nothing was run or written"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("strict", [False, True])
def test_strict_after_the_runs_writes_nothing(tmp_path, strict):
    """A reference within the limits that the controllers need too much torque for."""
    flags = ("--strict",) if strict else ()
    result = pdrbf(
        "run", str(STEP), "--set", "reference.amplitude=[3.0, 3.0]",
        "--set", "actuators.saturation=false", "--set", "actuators.effort_limit=[50, 50]",
        "--set", "duration=0.5", "--set", "reference.step_time=0",
        "--no-figures", "--out", "r", *flags, cwd=tmp_path,
    )  # fmt: skip
    warnings = [line for line in result.stderr.splitlines() if "pdrbf: warning:" in line]
    assert len(warnings) == 2, result.stderr  # torque-limit × 2 controllers
    if strict:
        assert result.returncode == 2
        assert result.stderr.strip().splitlines()[-1] == (
            "pdrbf: error: --strict: 2 warnings (above); nothing was written"
        )
        assert list(tmp_path.iterdir()) == []
    else:
        assert result.returncode == 0, result.stderr
        assert (tmp_path / "r" / "metrics.json").is_file()


def test_sweeps_and_tuning_warn_before_they_run(tmp_path):
    montecarlo = pdrbf(
        "sweep", "montecarlo", str(STEP), "--count", "2", "--perturb", "0.1",
        "--set", "duration=0.2", "--strict", "--out", "mc", cwd=tmp_path,
    )  # fmt: skip
    assert montecarlo.returncode == 2
    assert "[after-end]" in montecarlo.stderr
    tune = pdrbf(
        "tune", str(STEP), "--params", "kp", "--budget", "12", "--set", "duration=6",
        "--strict", "--out", "t", cwd=tmp_path,
    )  # fmt: skip
    assert tune.returncode == 2
    (warning,) = [line for line in tune.stderr.splitlines() if "pdrbf: warning:" in line]
    assert warning.startswith("pdrbf: warning: pdg_rbfnn: --budget 12 allows 1 generation")
    assert warning.endswith("[tuning-budget]")
    assert list(tmp_path.iterdir()) == []


def test_the_delay_sweep_reports_warnings_in_json(tmp_path):
    result = pdrbf(
        "sweep", "delay", str(STEP), "--max-ms", "1", "--set", "duration=0.3", "--json",
        "--jobs", "1", "--out", "delay", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert [warning["kind"] for warning in payload["warnings"]] == ["after-end"]
    assert "pdrbf: warning: joint2's step at t = 5 s" in result.stderr
