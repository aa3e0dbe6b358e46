"""Events during a run (pdrbf_pin.events, ``[[events]]``): a payload picked up and released, a
parameter changed, in both loops and the numpy fallback; what a Monte Carlo sweep perturbs
(``--perturb-only``) and varies (``--vary``)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_URDF, REPO, pdrbf

from pdrbf_pin import plant
from pdrbf_pin.controllers import (
    PAPER_KD,
    PAPER_KP,
    FilteredRBFController,
    PDGravityController,
    RBFNNController,
)
from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.events import EventRange, PayloadEvent, SetEvent, plant_at, plant_phases
from pdrbf_pin.experiments import (
    Experiment,
    drawn_plants,
    plant_draws,
    run_experiment,
    save_run,
)
from pdrbf_pin.references import StepReference
from pdrbf_pin.run_warnings import setup_warnings
from pdrbf_pin.simulation import SimulationSettings, simulate
from pdrbf_pin.sweeps import montecarlo

EXAMPLE = REPO / "experiments" / "examples" / "payload_event.toml"
#: A constant reference (steps at t = 0): a stateless law's torque depends on the state
#: alone, so a run started from a state at t_k continues another run from t_k on, bit for bit.
HOLD = StepReference.create([0.5, 0.3], [0.0, 0.0])
PERIOD = 1e-3
PAYLOAD = PayloadEvent(0.2, "tool", 1.0, release=0.4)
native_only = pytest.mark.skipif(not plant.NATIVE, reason=plant.native_status())


def settings(duration: float) -> SimulationSettings:
    return SimulationSettings(duration, PERIOD, plant_step=PERIOD)


def pdg(arm):
    return PDGravityController(arm, PAPER_KP, PAPER_KD)


def run(arm, duration, events=(), law=pdg, nominal=None, **options):
    """``law`` on the nominal model (default: the first plant) controlling ``arm``."""
    nominal = nominal or (arm if not isinstance(arm, list) else arm[0])
    return simulate(arm, law(nominal), HOLD, settings(duration), events=events, **options)


def test_a_payload_acts_from_its_sample_on_and_its_release_restores_the_arm(paper_arm):
    """From t = 0.2 s the plant is the heavier arm (a run of it started from the state at
    0.2 s gives the same bits), from 0.4 s the arm again; before 0.2 s nothing changed."""
    with_event = run(paper_arm, 0.6, [PAYLOAD])
    alone = run(paper_arm, 0.6)
    picked, released = 200, 400
    np.testing.assert_array_equal(with_event.q[0, : picked + 1], alone.q[0, : picked + 1])
    assert not np.array_equal(with_event.q[0, picked + 1 :], alone.q[0, picked + 1 :])
    heavy = plant_at(paper_arm, [PAYLOAD], 0.2)
    start = {"q0": with_event.q[0, picked], "v0": with_event.v[0, picked]}
    carried = run(heavy, 0.2, nominal=paper_arm, **start)
    np.testing.assert_array_equal(with_event.q[0, picked : released + 1], carried.q[0])
    start = {"q0": with_event.q[0, released], "v0": with_event.v[0, released]}
    after = run(paper_arm, 0.2, **start)
    np.testing.assert_array_equal(with_event.q[0, released:], after.q[0])


def test_the_heavier_plant_is_the_arm_with_the_payload_at_the_frame(paper_arm):
    """1 kg at the tool frame (the tip of link 2, 1 m from joint 2): ABA of the phase's
    model is that of the arm whose link 2 carries the point mass there."""
    com = (0.05, 0.0, 0.02)
    event = PayloadEvent(0.1, "tool", 1.0, com=com, inertia=(1e-3, 0, 0, 2e-3, 0, 2e-3))
    base, heavy = plant_phases(paper_arm, [event])
    assert base is paper_arm
    model = paper_arm.model.copy()
    body = pin.Inertia(1.0, np.array([1.0, 0.0, 0.0]) + com, np.diag([1e-3, 2e-3, 2e-3]))
    model.inertias[2] = model.inertias[2] + body
    q, v, tau = np.array([0.3, -0.5]), np.array([0.2, 0.1]), np.array([4.0, -1.0])
    expected = pin.aba(model, model.createData(), q, v, tau)
    actual = pin.aba(heavy.model, heavy.model.createData(), q, v, tau)
    np.testing.assert_allclose(actual, expected, rtol=1e-12)
    assert heavy.model.inertias[2].mass == pytest.approx(2.0, abs=1e-12)
    assert paper_arm.model.inertias[2].mass == pytest.approx(1.0, abs=1e-12)  # not touched


def test_a_set_event_doubles_a_damping_from_its_time(paper_arm):
    doubled = SetEvent.from_tables(0.25, scales={"joint2": {"damping": 2.0}})
    phases = plant_phases(paper_arm, [doubled])
    np.testing.assert_allclose(phases[1].damping, paper_arm.damping * [1.0, 2.0], rtol=0)
    with_event = run(paper_arm, 0.5, [doubled])
    start = {"q0": with_event.q[0, 250], "v0": with_event.v[0, 250]}
    np.testing.assert_array_equal(
        with_event.q[0, 250:], run(phases[1], 0.25, nominal=paper_arm, **start).q[0]
    )
    # A set after a set acts on the value then: ×2 and ×3 is ×6.
    tripled = SetEvent.from_tables(0.3, scales={"joint2": {"damping": 3.0}})
    last = plant_phases(paper_arm, [doubled, tripled])[-1]
    assert last.damping[1] == pytest.approx(6.0 * paper_arm.damping[1], rel=1e-12)


def test_no_events_or_events_after_the_end_change_nothing(paper_arm):
    today = run(paper_arm, 0.3)
    for events in ((), [PayloadEvent(0.3, "tool", 2.0)]):
        again = run(paper_arm, 0.3, events)
        np.testing.assert_array_equal(today.q, again.q)
        np.testing.assert_array_equal(today.tau, again.tau)


LAWS = {
    "pdg_rbfnn": lambda arm: RBFNNController(arm, PAPER_KP, PAPER_KD, alpha=0.05),
    "filtered": lambda arm: FilteredRBFController(arm, [16.0, 20.0], [3.0, 1.0], gamma=20.0),
}


def events_per_run():
    """Two runs with their own payload masses and one damping change at the same instants."""
    change = SetEvent.from_tables(0.15, {"joint1": {"damping": 0.4}})
    return [
        [PayloadEvent(0.1, "link2", mass, com=(0.5, 0, 0), release=0.25), change]
        for mass in (0.5, 2.0)
    ]


@pytest.mark.usefixtures("numeric_kernels")
@native_only
@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_compiled_loop_the_python_loop_and_the_fallback_agree_bit_for_bit(paper_arm, law):
    arms = [paper_arm, paper_arm.perturbed({"link1.mass": 1.2})]
    options = {"events": events_per_run(), "law": LAWS[law]}
    compiled = run(arms, 0.3, compiled=True, **options)
    python = run(arms, 0.3, compiled=False, **options)
    fallback = run(arms, 0.3, native=False, **options)
    assert not fallback.native
    alone = run(arms, 0.3, law=LAWS[law])
    assert not np.array_equal(compiled.q, alone.q)  # the events acted
    assert not np.array_equal(compiled.q[0], compiled.q[1])
    for other in (python, fallback):
        for name in ("q", "v", "tau"):
            np.testing.assert_array_equal(getattr(compiled, name), getattr(other, name), name)
        for name, values in other.signals.items():
            np.testing.assert_array_equal(compiled.signals[name], values, err_msg=name)


def test_runs_must_share_their_event_instants(paper_arm):
    late = [[PayloadEvent(0.1, "tool", 1.0)], [PayloadEvent(0.2, "tool", 1.0)]]
    with pytest.raises(SimulationError, match="same instants"):
        run([paper_arm, paper_arm], 0.3, late)


# ------------------------------------------------------------------------ experiment files


def experiment(*events, **extra):
    raw = {
        "name": "events",
        "duration": 0.5,
        "plant": {"urdf": str(PAPER_URDF)},
        "nominal": {"urdf": str(PAPER_URDF)},
        "reference": {"kind": "step", "amplitude": [0.5, 0.3], "step_time": [0.0, 0.0]},
        "controllers": {"pdg": {"kp": list(PAPER_KP), "kd": list(PAPER_KD)}},
        "events": list(events),
        **extra,
    }
    return Experiment.from_dict(raw)


PICK = {"kind": "payload", "time": 0.2, "frame": "tool", "mass": 1.0}


@pytest.mark.parametrize(
    ("event", "message"),
    [
        ({**PICK, "frame": "tol"}, r"events\.0\.frame: the plant has no frame 'tol' \(did you mean 'tool'\?\)"),
        ({**PICK, "frame": "base_link"}, r"events\.0\.frame: frame 'base_link' is fixed to the base"),
        ({**PICK, "release": 0.1}, r"events\.0\.release: expected a release after the pick-up at t = 0\.2 s"),
        ({**PICK, "mass": -1.0}, r"events\.0\.mass: expected a mass > 0 kg, got -1"),
        ({**PICK, "inertia": [1.0, 0.1, 0.1]}, r"events\.0\.inertia: inertia violates the triangle inequality"),
        ({**PICK, "inertia": [1.0, 0.1]}, r"events\.0\.inertia: expected 3 or 6 numbers"),
        ({"kind": "set", "time": 0.1, "set": {"joint9": {"damping": 1.0}}}, r"events\.0\.set joint9\.damping: unknown link or joint 'joint9'"),
        ({"kind": "set", "time": 0.1, "scale": {"joint2": {"dampin": 2.0}}}, r"events\.0\.scale joint2\.dampin: unknown parameter; 'joint2' has damping"),
        ({"kind": "set", "time": 0.1, "set": {"joint2": {"damping": -1.0}}}, r"events\.0.*damping must be >= 0"),
        ({"kind": "set", "time": 0.1}, r"events\.0\.set: expected a set or a scale table"),
    ],
)  # fmt: skip
def test_bad_events_are_one_line_naming_the_field(event, message):
    with pytest.raises(ConfigError, match=message):
        experiment(event).build()


def test_the_automatic_plant_step_sees_every_phase():
    stiff = {"kind": "set", "time": 0.2, "set": {"joint2": {"damping": 1000.0}}}
    assert experiment().build().settings.substeps == 1
    assert experiment(stiff).build().settings.substeps > 1


def test_warnings_for_events_off_the_instants_or_after_the_end():
    setup = experiment({**PICK, "time": 0.2005, "release": 0.7}).build()
    lines = {warning.kind: warning.message for warning in setup_warnings(setup)}
    assert "events.0.time = 0.2005 s acts from t = 0.201 s" in lines["event-timing"]
    assert "event 0's release at t = 0.7 s (events.0.release)" in lines["after-end"]


def test_an_override_reaches_into_the_events():
    changed = Experiment.load(EXAMPLE, ["events.0.mass=2.5", "events.0.release=1.5"]).build()
    assert (changed.events[0].mass, changed.events[0].release) == (2.5, 1.5)
    with pytest.raises(
        ConfigError, match=r"events\.1\.mass: events has 1 table: expected an index"
    ):
        Experiment.load(EXAMPLE, ["events.1.mass=2.5"])


def test_the_example_runs_and_its_results_record_the_events(tmp_path):
    run = run_experiment(Experiment.load(EXAMPLE, ["duration=2.5"]))
    save_run(run, tmp_path / "r", figures=False)
    (record,) = json.loads((tmp_path / "r" / "metrics.json").read_text())["events"]
    assert record["applied"] == {"sample": 1000, "at": 1.0}
    assert record["released"] == {"sample": 2000, "at": 2.0}
    assert record["frame"] == "tool"
    readme = (tmp_path / "r" / "README.md").read_text()
    assert "payload 1 kg on tool at t = 1 s, released at t = 2 s: acts from sample 1000" in readme
    assert not run.diverged


# ---------------------------------------------------------------------------- sweeps


def test_perturb_only_draws_only_the_matching_parameters():
    setup = experiment(PICK).build()
    original = setup.plant.parameters()
    draws = plant_draws(setup, 0.3, perturb_only=["*.mass", "joint2.damping"])
    seeds = np.random.SeedSequence(5).spawn(3)
    values = [draws.draw(original, seed)[0] for seed in seeds]
    plants, _ = drawn_plants(setup, draws, values, [{}] * 3)
    for arm in plants:
        changed = {
            key for key, value in arm.parameters().items() if abs(value - original[key]) > 1e-12
        }
        assert changed == {"link1.mass", "link2.mass", "joint2.damping"}
    # Inertia entries alone keep the tensor physical (the others stay as they are).
    inertia = plant_draws(setup, 0.3, perturb_only=["link1.iyy"])
    drawn = inertia.draw(original, seeds[0])[0]
    assert list(drawn) == ["link1.iyy"]
    with pytest.raises(ConfigError, match=r"'ee_link\.\*' matches no perturbed parameter"):
        plant_draws(setup, 0.3, perturb_only=["ee_link.*"])


def test_vary_draws_event_parameters_in_their_range_seeded(tmp_path):
    setup = experiment(PICK, {"kind": "set", "time": 0.3, "scale": {"joint2": {"damping": 2.0}}})
    setup = setup.build()
    vary = [
        EventRange.parse("events.0.mass=1:3"),
        EventRange.parse("events.1.scale.joint2.damping=1:4"),
    ]
    tables = []
    for batch_size in (4, 2):
        result = montecarlo(
            setup.with_overrides(["duration=0.3"]),
            count=4,
            fraction=0.0,
            seed=2,
            out_dir=tmp_path / f"b{batch_size}",
            batch_size=batch_size,
            vary=vary,
        )
        tables.append((tmp_path / f"b{batch_size}" / "samples.csv").read_text())
        masses = result.column("events.0.mass")
        assert np.all((masses >= 1.0) & (masses <= 3.0))
        assert len(set(masses.tolist())) == 4
        factors = result.column("events.1.scale.joint2.damping")
        assert np.all((factors >= 1.0) & (factors <= 4.0))
    assert tables[0] == tables[1]  # each sample's own seed: batching changes nothing
    rows = list(csv.DictReader((tmp_path / "b4" / "samples.csv").open()))
    assert "link1.mass" not in rows[0]  # --perturb 0: no parameter perturbed
    record = json.loads((tmp_path / "b4" / "sweep.json").read_text())
    assert record["vary"] == {
        "events.0.mass": [1.0, 3.0],
        "events.1.scale.joint2.damping": [1.0, 4.0],
    }
    assert record["perturb_only"] is None
    itae = result.column("pdg.itae")
    assert len(set(itae.tolist())) == 4  # each plant carried its own payload


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("events.0.mas=1:3", r"vary events\.0\.mas: event 0 is a payload: its varied parameter is mass"),
        ("events.3.mass=1:3", r"vary events\.3\.mass: no event 3: the experiment has 1"),
        ("events.0.mass=-1:3", r"expected masses > 0 kg"),
        ("events.0.mass=3:1", r"expected finite LOW <= HIGH"),
    ],
)  # fmt: skip
def test_bad_ranges(text, message):
    setup = experiment(PICK).build()
    with pytest.raises(ConfigError, match=message):
        plant_draws(setup, 0.2, vary=[EventRange.parse(text)])
    with pytest.raises(ConfigError, match=r"expected KEY=LOW:HIGH"):
        EventRange.parse("events.0.mass=2")
    with pytest.raises(
        ConfigError, match=r"got 0 \(0 perturbs no parameter: only with event ranges to vary\)"
    ):
        plant_draws(setup, 0.0)


def test_the_cli_takes_perturb_only_and_vary_and_refuses_a_resume_with_others(tmp_path):
    common = ["sweep", "montecarlo", str(EXAMPLE), "--count", "2", "--set", "duration=0.2"]
    common += ["--jobs", "1", "--out", "mc"]
    first = pdrbf(*common, "--perturb", "0.1", "--perturb-only", "*.mass", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    header = (tmp_path / "mc" / "samples.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["sample", "link1.mass", "link2.mass", "events.0.mass"]
    again = pdrbf(
        *common, "--perturb", "0.1", "--resume", "--vary", "events.0.mass=1:2", cwd=tmp_path
    )
    assert again.returncode == 2
    assert "cannot resume: perturb_only" in again.stderr
    assert 'varied event ranges {"events.0.mass": [0.5, 2.0]} in the sweep' in again.stderr
    wrong = pdrbf(*common, "--perturb", "0.1", "--perturb-only", "tool.*", "--force", cwd=tmp_path)
    assert wrong.returncode == 2
    assert wrong.stderr.count("\n") == 1
    assert "--perturb-only: 'tool.*' matches no perturbed parameter" in wrong.stderr


def test_robust_tuning_draws_its_plants_as_a_sweep_does():
    from pdrbf_pin.tuning import tune

    setup = Experiment.load(EXAMPLE, ["duration=0.2"]).build()
    options = {"controller": "pdg", "params": ["kp"], "budget": 5, "robust": 2, "perturb": 0.1}
    result = tune(
        setup, **options, perturb_only=["*.mass"], vary=[EventRange.parse("events.0.mass=1:2")]
    )
    assert np.isfinite(result.best_score)
    assert result.evaluations == 5
    with pytest.raises(
        ConfigError, match=r"perturb_only: 'tool\.\*' matches no perturbed parameter"
    ):
        tune(setup, **options, perturb_only=["tool.*"])
