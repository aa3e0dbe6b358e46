"""References from the experiment file: waypoints, CSV samples, Cartesian paths; the
feasibility check of a reference against the limits; a Python reference's provenance."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_URDF, REPO, pdrbf

from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment, load_results, run_experiment, save_run
from pdrbf_pin.model import ArmModel
from pdrbf_pin.references import FunctionReference, check_derivatives
from pdrbf_pin.run_warnings import reference_warnings
from pdrbf_pin.trajectories import (
    cartesian_reference,
    read_samples,
    sample_reference,
    samples_csv,
    waypoint_reference,
)

TIMES = [0.5, 1.5, 2.5]
POSITIONS = [[0.0, 0.0], [0.8, -0.5], [0.3, 0.4]]
# Instants inside the segments, away from the knots (where the third derivative jumps).
INSIDE = np.concatenate([np.linspace(0.52, 1.48, 40), np.linspace(1.52, 2.48, 40)])
JOINTS = ["joint1", "joint2"]


def _experiment(
    reference: dict[str, object], duration: float = 1.0, **extra: object
) -> Experiment:
    raw = {
        "name": "reference",
        "duration": duration,
        "plant": {"urdf": str(PAPER_URDF)},
        "nominal": {"urdf": str(PAPER_URDF)},
        "reference": reference,
        "controllers": {"pdg": {}},
        **extra,
    }
    return Experiment.from_dict(raw)


# -- waypoints -----------------------------------------------------------------------------


def test_quintic_waypoints_hit_positions_velocities_and_hold():
    velocities = [[0.0, 0.0], [0.2, -0.1], [0.0, 0.0]]
    reference = waypoint_reference(TIMES, POSITIONS, 2, velocities=velocities)
    q, v, a = reference.evaluate(np.array(TIMES))
    np.testing.assert_allclose(q, POSITIONS, atol=1e-14)
    np.testing.assert_allclose(v, velocities, atol=1e-13)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)  # zero accelerations at the waypoints
    before, _, _ = reference.evaluate(np.array([0.0, 0.3]))
    after, v_after, a_after = reference.evaluate(np.array([2.6, 10.0]))
    np.testing.assert_array_equal(before, [POSITIONS[0]] * 2)
    np.testing.assert_allclose(after, [POSITIONS[-1]] * 2, atol=1e-14)
    assert not v_after.any()
    assert not a_after.any()
    assert check_derivatives(reference, INSIDE) < 1e-6


def test_quintic_segment_is_minimum_jerk():
    """At rest at both ends, a segment is 10τ³ - 15τ⁴ + 6τ⁵ (jtraj)."""
    reference = waypoint_reference([0.0, 2.0], [[0.0], [1.0]], 1)
    tau = np.linspace(0.0, 1.0, 11)
    q, _, _ = reference.evaluate(2.0 * tau)
    np.testing.assert_allclose(q[:, 0], 10 * tau**3 - 15 * tau**4 + 6 * tau**5, atol=1e-14)


@pytest.mark.parametrize("boundary", ["clamped", "natural", "not-a-knot"])
def test_cubic_spline_waypoints_and_their_end_conditions(boundary):
    reference = waypoint_reference(
        TIMES, POSITIONS, 2, interpolation="cubic-spline", boundary=boundary
    )
    q, v, a = reference.evaluate(np.array(TIMES))
    np.testing.assert_allclose(q, POSITIONS, atol=1e-14)
    ends = [0, -1]
    if boundary == "clamped":
        np.testing.assert_allclose(v[ends], 0.0, atol=1e-13)
    if boundary == "natural":
        np.testing.assert_allclose(a[ends], 0.0, atol=1e-12)
    assert check_derivatives(reference, INSIDE) < 1e-6


@pytest.mark.parametrize(
    ("reference", "message"),
    [
        (
            {"times": [0.0, 1.0, 1.0], "positions": [[0, 0]] * 3},
            r"reference.times: times must increase strictly: 1 s \(waypoint 2\) is not after 1 s",
        ),
        (
            {"times": [0.0, 1.0], "positions": [[0, 0]]},
            r"reference.positions: expected 2 rows \(one per waypoint time\), got 1",
        ),
        (
            {"times": [0.0, 1.0], "positions": [[0, 0], [0, 0, 0]]},
            r"reference.positions\[1\]: expected 2 finite values, got \[0.0, 0.0, 0.0\]",
        ),
        (
            {
                "times": [0.0, 1.0],
                "positions": [[0, 0], [1, 1]],
                "velocities": [[0, 0], [0, 0]],
                "interpolation": "cubic-spline",
            },
            r'reference.velocities: velocities apply to interpolation = "quintic"',
        ),
    ],
)
def test_waypoint_errors_name_the_field(reference, message):
    experiment = _experiment({"kind": "waypoints", **reference})
    with pytest.raises(ConfigError, match=message):
        experiment.build()


def test_example_waypoints_file_builds_and_reaches_its_waypoints():
    setup = Experiment.load(REPO / "experiments" / "examples" / "waypoints.toml").build()
    q, _, _ = setup.reference.evaluate(np.array(TIMES))
    np.testing.assert_allclose(q, POSITIONS, atol=1e-14)
    assert reference_warnings(setup) == []


# -- CSV -----------------------------------------------------------------------------------


def _write(tmp_path: Path, text: str, name: str = "trajectory.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_csv_units_in_the_header_and_smoothing_recorded(tmp_path):
    times = np.linspace(0.0, 2.0, 41)
    degrees = np.column_stack([30 * np.sin(times), 10 * times])
    rows = "\n".join(
        f"{1000 * t!r},{a!r},{b!r}"
        for t, (a, b) in zip(times.tolist(), degrees.tolist(), strict=True)
    )
    path = _write(tmp_path, f"# a recorded motion\nt [ms], q1 [deg], joint2\n{rows}\n")
    samples = read_samples(path, JOINTS, units="deg")
    np.testing.assert_allclose(samples.t, times, rtol=1e-15)
    np.testing.assert_allclose(samples.q, np.radians(degrees), rtol=1e-15)
    assert samples.units == {"t": "ms", "q1": "deg", "joint2": "deg"}
    exact = sample_reference(samples)
    q, _, _ = exact.evaluate(times)
    np.testing.assert_allclose(q, np.radians(degrees), atol=1e-14)  # interpolates
    assert check_derivatives(exact, np.linspace(0.02, 1.98, 50) + 1e-3) < 1e-6
    smooth = sample_reference(samples, smoothing=1e-3)
    assert smooth.describe()["smoothing"] == 1e-3
    assert "λ = 0.001" in smooth.describe()["derivatives"]
    assert check_derivatives(smooth, np.linspace(0.02, 1.98, 50) + 1e-3) < 1e-6


def test_csv_with_derivatives_hits_every_sample(tmp_path):
    times = np.linspace(0.0, 1.0, 11)
    q = np.column_stack([np.sin(times), times**2])
    v = np.column_stack([np.cos(times), 2 * times])
    a = np.column_stack([-np.sin(times), np.full_like(times, 2.0)])
    path = _write(tmp_path, samples_csv(times, q, v, a))
    reference = sample_reference(read_samples(path, JOINTS))
    got = reference.evaluate(times)
    for actual, expected in zip(got, (q, v, a), strict=True):
        np.testing.assert_allclose(actual, expected, atol=1e-9)
    assert "quintic Hermite" in reference.describe()["derivatives"]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("0.0,0,0\n0.1,0\n", r"row 3: 2 values, the header has 3 columns"),
        ("0.0,0,0\n0.1,0,x\n", r"row 3: column 'q2': 'x' is not a number"),
        ("0.0,0,0\n0.1,nan,0\n", r"row 3: column 'q1' is nan \(expected a finite number\)"),
        ("0.0,0,0\n0.2,0,0\n\n0.1,0,0\n", r"row 5: t = 0.1 is not after the previous row's 0.2"),
    ],
)
def test_csv_bad_row_is_one_line_naming_the_row(tmp_path, body, message):
    path = _write(tmp_path, "t,q1,q2\n" + body)
    with pytest.raises(ConfigError, match=rf"trajectory.csv: {message}"):
        read_samples(path, JOINTS)


def test_csv_unknown_column_says_the_closest(tmp_path):
    path = _write(tmp_path, "t,q1,q_2\n0,0,0\n1,0,0\n")
    with pytest.raises(ConfigError, match=r"row 1: unknown column 'q_2' \(did you mean 'q2'\?\)"):
        read_samples(path, JOINTS)


def test_csv_error_through_the_cli_is_exit_2_one_line(tmp_path):
    _write(tmp_path, "t [s],q1,q2\n0,0,0\n0.5,0.1\n")
    experiment = tmp_path / "exp.toml"
    experiment.write_text(
        f'name = "csv"\nduration = 0.5\n[plant]\nurdf = "{PAPER_URDF}"\n[nominal]\n'
        f'urdf = "{PAPER_URDF}"\n[reference]\nkind = "csv"\nfile = "trajectory.csv"\n'
        "[controllers.pdg]\n",
        encoding="utf-8",
    )
    result = pdrbf("run", str(experiment), "--out", str(tmp_path / "out"), "--no-figures")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"pdrbf: error: {experiment}: reference.file: {tmp_path / 'trajectory.csv'}: row 3: 2 "
        "values, the header has 3 columns"
    ]


# -- Cartesian -----------------------------------------------------------------------------


def test_cartesian_path_on_the_paper_arm(paper_arm):
    """Position only (a planar arm): the frame is at each waypoint, the IK residual small."""
    targets = [[1.2, 0.0, 0.8], [0.5, 0.0, 1.5], [1.5, 0.0, -0.5]]
    reference = cartesian_reference(
        paper_arm, "tool", [0.0, 1.0, 2.0], targets, q_start=np.array([0.3, 0.6])
    )
    record = reference.describe()
    assert record["ik_residual_m"] < 1e-9
    assert record["spline_residual_m"] < 1e-6
    q, _, _ = reference.evaluate(np.array([0.0, 1.0, 2.0]))
    for joints, target in zip(q, targets, strict=True):
        np.testing.assert_allclose(paper_arm.end_effector_position(joints), target, atol=1e-9)
    assert check_derivatives(reference, np.linspace(0.05, 1.95, 40) + 1e-3) < 1e-6
    assert reference.notes()[0].startswith("cartesian reference: IK of frame 'tool' at 201")


def test_cartesian_path_with_orientation_on_ur5():
    arm = ArmModel.load(robot="ur5")
    q0 = np.array([0.0, -1.2, 1.5, -1.8, -1.57, 0.0])
    data = arm.new_data()
    frame = arm.model.getFrameId("tool0")
    pin.framesForwardKinematics(arm.model, data, q0)
    start = data.oMf[frame]
    p0, rpy = np.array(start.translation), np.array(pin.rpy.matrixToRpy(start.rotation))
    positions = [p0, p0 + np.array([0.1, 0.1, 0.0]), p0 + np.array([0.0, 0.1, 0.15])]
    orientations = [rpy, rpy + np.array([0.0, 0.0, 0.3]), rpy]
    reference = cartesian_reference(
        arm, "tool0", [0.0, 1.0, 2.0], positions, orientations=orientations, q_start=q0
    )
    record = reference.describe()
    assert record["ik_residual_m"] < 1e-9
    assert record["ik_residual_rad"] < 1e-9
    q, _, _ = reference.evaluate(np.array([1.0]))
    pin.framesForwardKinematics(arm.model, data, q[0])
    reached = data.oMf[frame]
    np.testing.assert_allclose(reached.translation, positions[1], atol=1e-9)
    wanted = pin.rpy.rpyToMatrix(*orientations[1])
    np.testing.assert_allclose(reached.rotation, wanted, atol=1e-9)


def test_unreachable_waypoint_is_named(paper_arm):
    with pytest.raises(
        ConfigError,
        match=r"reference.positions: waypoint 1 \(2.5, 0, 0 m at t = 1 s\) is out of reach of "
        r"frame 'tool' within the joint limits: the IK stops .* m from it \(tolerance 0.001 m\)",
    ):
        cartesian_reference(paper_arm, "tool", [0.0, 1.0], [[1.5, 0.0, 0.0], [2.5, 0.0, 0.0]])


def test_unknown_frame_says_the_closest():
    experiment = _experiment(
        {"kind": "cartesian", "frame": "tol", "times": [0, 1], "positions": [[1, 0, 0]] * 2}
    )
    with pytest.raises(
        ConfigError, match=r"reference.frame: the arm has no frame 'tol' \(did you mean 'tool'\?\)"
    ):
        experiment.build()


# -- feasibility ---------------------------------------------------------------------------


def test_feasibility_lines_for_a_reference_beyond_the_limits():
    """3.5 rad in 0.3 s on the paper arm: past joint 1's range, its speed limit and the
    200 N·m effort limits; one line per joint and quantity at the worst instant."""
    setup = _experiment(
        {"kind": "waypoints", "times": [0.0, 0.3], "positions": [[0.0, 0.0], [3.5, -3.0]]}
    ).build()
    lines = [warning.line() for warning in reference_warnings(setup)]
    assert lines == [
        "reference needs 3.5 rad at joint 'joint1' at t = 0.30 s; its range is [-3.14, 3.14] "
        "rad [reference-limit]",
        "reference needs 21.9 rad/s at joint 'joint1' at t = 0.15 s; its limit is 20 rad/s "
        "[reference-limit]",
        "reference needs 432 N·m at joint 'joint1' at t = 0.06 s; its limit is 200 N·m "
        "[reference-limit]",
        "reference needs 236 N·m at joint 'joint2' at t = 0.15 s; its limit is 200 N·m "
        "[reference-limit]",
    ]


def test_feasibility_uses_the_runs_effort_limits():
    """A step's holding torque (gravity) against [actuators] effort_limit: 1 N·m."""
    setup = _experiment(
        {"kind": "step", "amplitude": [0.2, 0.0], "step_time": [0.5, 0.0]},
        actuators={"effort_limit": [100.0, 1.0]},
    ).build()
    lines = [warning.line() for warning in reference_warnings(setup)]
    assert len(lines) == 1
    assert lines[0].startswith("reference needs ")
    assert lines[0].endswith(
        "at joint 'joint2' at t = 0.00 s; its limit is 1 N·m [reference-limit]"
    )


# -- a Python reference's provenance --------------------------------------------------------


def wave(times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth test reference (module-level: it has a qualified name)."""
    q = np.column_stack([0.3 * np.sin(times), 0.2 * np.cos(times)])
    v = np.column_stack([0.3 * np.cos(times), -0.2 * np.sin(times)])
    a = np.column_stack([-0.3 * np.sin(times), -0.2 * np.cos(times)])
    return q, v, a


def test_python_reference_is_recorded_by_its_samples(tmp_path):
    setup = _experiment({"kind": "step", "amplitude": 0.5, "step_time": 0.0}, duration=0.2)
    setup_python = setup.build().with_reference(FunctionReference(2, wave))
    run = run_experiment(setup_python)
    out = save_run(run, tmp_path / "run", figures=False)
    saved = tomllib.loads((out / "experiment.toml").read_text(encoding="utf-8"))
    assert saved["reference"]["kind"] == "csv"  # never the file's step
    assert saved["reference"]["file"] == "inputs/reference.csv"
    name = f"{wave.__module__}.wave"
    assert saved["provenance"]["reference"] == f"python function {name}"
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["reference"]["kind"] == "python"
    assert metrics["reference"]["sha256"] == saved["reference"]["sha256"]
    readme = (out / "README.md").read_text(encoding="utf-8")
    assert f"Reference: python function {name}, sha256 " in readme
    assert "step" not in readme.split("Reference:")[1].splitlines()[0]
    experiment, results = load_results(out)  # the directory reruns what ran
    reloaded = experiment.build().reference
    tracked = results["pdg"]
    q, v, a = reloaded.evaluate(tracked.t)
    np.testing.assert_array_equal(q, tracked.q_d)
    np.testing.assert_allclose(v, tracked.v_d, atol=1e-12)
    np.testing.assert_allclose(a, tracked.a_d, atol=1e-8)


def test_file_reference_is_not_a_python_one():
    setup = _experiment({"kind": "step", "amplitude": 0.5, "step_time": 0.0}, duration=0.1).build()
    assert not setup.python_reference
    run = run_experiment(setup)
    assert run.reference_samples() is None
    assert run.metrics_dict()["reference"] == {"kind": "step"}


def _swing(times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.stack([0.1 * np.sin(times), 0.2 * np.sin(times)], axis=1)
    v = np.stack([0.1 * np.cos(times), 0.2 * np.cos(times)], axis=1)
    return q, v, -q


def test_python_reference_survives_overrides_and_is_refused_by_worker_commands(tmp_path):
    from pdrbf_pin import sweeps

    setup = Experiment.load(REPO / "experiments/paper/step.toml", ["duration=0.1"]).build()
    tracked = setup.with_reference(FunctionReference(2, _swing))
    # A delay sweep's variants keep it (they run in this process) ...
    assert tracked.with_overrides(["delay_samples=1"]).python_reference
    # ... a Monte Carlo sweep's workers would rebuild the file's step: refused, nothing run.
    with pytest.raises(ConfigError, match=r"cannot track the Python reference .*_swing"):
        sweeps.montecarlo(tracked, count=2, fraction=0.1, seed=1, out_dir=tmp_path / "mc")
    assert not (tmp_path / "mc").exists()
