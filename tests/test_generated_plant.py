"""The plant step on the generated ABA (pdrbf_pin.kernels) inside the extension's PlantBatch:
the same plant as numeric Pinocchio to round-off (every stage: damping, Coulomb friction,
springs, effort limits, both integrators), the compiled loop = the Python loop bit for bit on
it, and the paper's four experiments with the same indices (the chaotic sinusoid's adaptive
run: overlapping round-off ensembles). On by default where the kernels can be built;
``PDRBF_KERNELS=numeric`` turns it off, and every result says which ABA ran. The nominal
model's G and RNEA (``ModelBatch``, what the laws ask of it) run on the generated kernels too.

Kernels are built into pytest's cache folder, as in tests/test_kernels.py; without CasADi or a
compiler the generated tests are skipped (failed under ``PDRBF_REQUIRE_NATIVE=1``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_URDF, REPO
from test_compiled_loop import CASES, LAWS, REFERENCE, assert_identical, both
from test_engine import sample_plants
from test_kernels import fresh_table  # noqa: F401  (autouse: each test loads kernels afresh)

from pdrbf_pin import _native, kernels, plant
from pdrbf_pin.errors import SimulationError
from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.model import ArmModel
from pdrbf_pin.plant import ModelBatch, PlantBatch, SpringRows
from pdrbf_pin.roundoff import roundoff_ensemble
from pdrbf_pin.simulation import SimulationSettings, simulate

pytestmark = pytest.mark.skipif(not plant.NATIVE, reason=plant.native_status())

#: Generated against numeric plant after a few hundred sub-steps (the kernels' own bound is
#: 1e-12 per evaluation; the integrator carries it, it does not grow it here).
STEP_RELATIVE = 1e-11
#: The issue's bound on the experiments' aggregate indices.
INDEX_RELATIVE = 1e-10
PAPER = REPO / "experiments" / "paper"


@pytest.fixture
def generated(kernel_cache: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """PDRBF_KERNELS=generated over the test cache."""
    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(kernel_cache))
    monkeypatch.setenv("PDRBF_KERNELS", "generated")
    return kernel_cache


def relative(actual: np.ndarray, expected: np.ndarray) -> float:
    scale = np.maximum(np.abs(expected).max(axis=-1), 1e-300)
    return float((np.abs(actual - expected).max(axis=-1) / scale).max())


def perturbed_rows(arm: ArmModel, count: int, seed: int) -> list[pin.Model]:
    """``count`` copies of ``arm``'s model, each body's inertia scaled by a seeded factor in
    [0.7, 1.3] and its joint origin moved by up to 1 cm: per-row parameter vectors."""
    rng = np.random.default_rng(seed)
    models = []
    for _ in range(count):
        model = arm.model.copy()
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            model.inertias[j] = pin.Inertia(
                rng.uniform(0.7, 1.3) * inertia.mass, inertia.lever, inertia.inertia
            )
            placement = model.jointPlacements[j]
            model.jointPlacements[j] = pin.SE3(
                placement.rotation, placement.translation + rng.uniform(-0.01, 0.01, 3)
            )
        models.append(model)
    return models


def spring_rows(models: list[pin.Model]) -> SpringRows:
    """One spring on the tool frame of every row, acting from sub-step 10."""
    frame = models[0].nframes - 1
    rows = len(models)
    return SpringRows(
        frames=np.full((rows, 1), frame, dtype=np.int64),
        anchor=np.tile([0.3, 0.0, 0.2], (rows, 1, 1)),
        stiffness=np.full((rows, 1, 3), 40.0),
        damping=np.full((rows, 1, 3), 2.0),
        steps=np.array([[10, 10_000]], dtype=np.int64),
    )


def stepped(models: list[pin.Model], kernel: str, integrator: str, steps: int) -> np.ndarray:
    """q, v after ``steps`` control steps of 2 sub-steps, with damping, friction, effort
    limits, a spring and a disturbance: ``(2, B, n)``."""
    rows, n = len(models), models[0].nv
    batch = PlantBatch(
        models,
        np.full((rows, n), 0.4),
        friction=np.full((rows, n), 0.3),
        effort_limit=np.full((rows, n), 8.0),
        springs=spring_rows(models),
        kernels=kernel,
    )
    assert batch.kernels == kernel
    rng = np.random.default_rng(7)
    q = rng.uniform(-0.5, 0.5, (rows, n))
    v = rng.uniform(-1.0, 1.0, (rows, n))
    alive, speed = np.ones(rows, dtype=bool), np.zeros(rows)
    for k in range(steps):
        tau = 12.0 * np.sin(0.05 * k + np.arange(n))[None, :] - 4.0 * q
        disturbance = np.full((2, n), 0.5 * math.cos(0.1 * k))
        tau = np.ascontiguousarray(np.broadcast_to(tau, q.shape))
        batch.step(q, v, tau, disturbance, 5e-4, 2, integrator, alive, speed, first_step=2 * k)
    return np.stack([q, v])


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
@pytest.mark.parametrize("name", ["arm2dof", "ur5"])
def test_the_generated_plant_step_is_the_numeric_one_to_round_off(
    generated: Path, name: str, integrator: str
) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF) if name == "arm2dof" else ArmModel.from_robot(name)
    models = perturbed_rows(arm, 4, seed=2)
    ours = stepped(models, "generated", integrator, 150)
    theirs = stepped(models, "numeric", integrator, 150)
    assert np.isfinite(theirs).all()
    assert relative(ours, theirs) <= STEP_RELATIVE
    assert not np.array_equal(ours, theirs)  # another ABA did run


def test_accelerations_on_the_generated_kernel(generated: Path) -> None:
    models = perturbed_rows(ArmModel.from_robot("ur5"), 3, seed=5)
    rng = np.random.default_rng(1)
    q, v, tau = (rng.uniform(-1.0, 1.0, (3, 6)) for _ in range(3))
    out = [np.zeros((3, 6)) for _ in range(2)]
    for kernel, result in zip(("generated", "numeric"), out, strict=True):
        batch = PlantBatch(
            models,
            np.full((3, 6), 0.5),
            friction=np.full((3, 6), 0.2),
            kernels=kernel,
        )
        batch.accelerations(q, v, tau, np.ones(3, dtype=bool), result)
    assert relative(out[0], out[1]) <= 1e-12


def test_generated_by_default_numeric_on_request(kernel_cache: Path, monkeypatch) -> None:
    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(kernel_cache))
    monkeypatch.delenv("PDRBF_KERNELS", raising=False)
    arm = ArmModel.from_urdf(PAPER_URDF)
    rows = ([arm.model], arm.damping[None, :])
    assert (PlantBatch(*rows).kernels, PlantBatch(*rows).kernels_reason) == ("generated", "")
    assert (ModelBatch(arm.model, 2).kernels, ModelBatch(arm.model, 2).kernels_reason) == (
        "generated",
        "",
    )
    assert PlantBatch(*rows, native=False, kernels="generated").kernels == "numeric"
    assert PlantBatch(*rows, kernels="numeric").kernels_reason == "kernels='numeric' asked for"
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    assert PlantBatch(*rows).kernels_reason == "PDRBF_KERNELS=numeric"
    monkeypatch.setenv("PDRBF_KERNELS", "generated")
    assert (PlantBatch(*rows).kernels, PlantBatch(*rows).kernels_reason) == ("generated", "")
    with pytest.raises(SimulationError, match=r"kernels: expected 'generated', 'numeric'"):
        PlantBatch(*rows, kernels="fast")


def test_rows_of_two_trees_cannot_share_a_kernel(generated: Path) -> None:
    paper = ArmModel.from_urdf(PAPER_URDF)
    other = ArmModel.from_robot("ur5")
    with pytest.raises(SimulationError, match=r"every model must have the same nv"):
        PlantBatch([paper.model, other.model], np.zeros((2, 2)))
    bent = paper.model.copy()
    bent.jointPlacements[2] = bent.jointPlacements[2] * pin.SE3(
        pin.utils.rpyToMatrix(0.1, 0, 0), np.zeros(3)
    )
    with pytest.raises(SimulationError, match=r"kernels: model 1's kinematic tree differs"):
        PlantBatch([paper.model, bent], np.zeros((2, 2)))


def test_the_extension_checks_the_kernel_and_its_parameters(generated: Path) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    found = kernels.load(arm.model)
    entry = found.aba_entry
    good = kernels.parameters(arm.model, np.zeros(2))[None, :]
    args = ([arm.model], arm.damping[None, :], 1, 0, None, None, 1e-2, None, None, None, None)
    with pytest.raises(ValueError, match=r"kernel_parameters: expected .*shape \(1, 28\)"):
        _native.PlantBatch(*args, None, entry, good[:, :-1])
    with pytest.raises(ValueError, match=r"kernel_parameters: expected finite values"):
        _native.PlantBatch(*args, None, entry, np.full_like(good, math.nan))
    with pytest.raises(ValueError, match=r"kernel_parameters: given without a kernel"):
        _native.PlantBatch(*args, None, None, good)
    ur5 = kernels.load(ArmModel.from_robot("ur5").model)
    with pytest.raises(ValueError, match=r"kernel: the kernel is for 6 joints, the models have 2"):
        _native.PlantBatch(*args, None, ur5.aba_entry, good)
    assert _native.PlantBatch(*args, None, entry, good).generated


@pytest.mark.parametrize("name", ["arm2dof", "ur5", "panda"])
def test_the_model_batch_on_the_generated_kernels(generated: Path, name: str) -> None:
    """G and RNEA of a nominal model, generated against numeric, at 100 seeded states; the
    regressor stays numeric Pinocchio's (bit for bit)."""
    arm = ArmModel.from_urdf(PAPER_URDF) if name == "arm2dof" else ArmModel.from_robot(name)
    rows = 100
    rng = np.random.default_rng(11)
    q = np.array([arm.sample_configuration(rng) for _ in range(rows)])
    v, a = rng.uniform(-2.0, 2.0, q.shape), rng.uniform(-10.0, 10.0, q.shape)
    ours, theirs = (ModelBatch(arm.model, rows, kernels=k) for k in ("generated", "numeric"))
    assert (ours.kernels, theirs.kernels) == ("generated", "numeric")
    for method, inputs in (("gravity", (q,)), ("inverse_dynamics", (q, v, a))):
        out = [np.zeros((rows, arm.n)) for _ in range(2)]
        for batch, result in zip((ours, theirs), out, strict=True):
            getattr(batch, method)(*inputs, result)
        assert relative(out[0], out[1]) <= 1e-12, method
    wide = [np.zeros((rows, arm.n, 10 * arm.n)) for _ in range(2)]
    for batch, result in zip((ours, theirs), wide, strict=True):
        batch.regressor(q, v, a, result)
    np.testing.assert_array_equal(wide[0], wide[1])


def test_the_extension_checks_the_model_batch_kernel(generated: Path) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    found = kernels.load(arm.model)
    good = kernels.parameters(arm.model, np.zeros(2))[None, :]
    with pytest.raises(ValueError, match=r"kernel: expected the addresses of pdrbf_gravity_one"):
        _native.ModelBatch(arm.model, 2, 1, 0, found.aba_entry, good)
    with pytest.raises(ValueError, match=r"kernel_parameters: expected .*shape \(1, 28\)"):
        _native.ModelBatch(arm.model, 2, 1, 0, found.model_entry, good[:, :-1])
    with pytest.raises(ValueError, match=r"kernel_parameters: expected finite values"):
        _native.ModelBatch(arm.model, 2, 1, 0, found.model_entry, np.full_like(good, math.nan))
    with pytest.raises(ValueError, match=r"kernel_parameters: given without a kernel"):
        _native.ModelBatch(arm.model, 2, 1, 0, None, good)
    ur5 = kernels.load(ArmModel.from_robot("ur5").model)
    with pytest.raises(ValueError, match=r"kernel: the kernel is for 6 joints, the models have 2"):
        _native.ModelBatch(arm.model, 2, 1, 0, ur5.model_entry, good)
    assert _native.ModelBatch(arm.model, 2, 1, 0, found.model_entry, good).generated


@pytest.mark.parametrize("case", ["plain", "disturbance", "saturation_friction", "semi_implicit"])
@pytest.mark.parametrize("law", ["pdg_rbfnn", "pidg", "ctc", "slotine_li", "filtered"])
def test_compiled_loop_equals_python_loop_on_the_generated_plant(
    generated: Path, law: str, case: str
) -> None:
    plants = sample_plants(ArmModel.from_urdf(PAPER_URDF), 3, fraction=0.3, seed=4)
    options = dict(CASES[case])
    options["settings"] = options.get("settings", SimulationSettings(0.3, 2e-3, plant_step=1e-3))
    compiled, python = both(plants, LAWS[law], **options)
    assert (compiled.kernels, python.kernels) == ("generated", "generated")
    assert_identical(compiled, python)


def test_a_result_says_which_aba_ran(generated: Path, monkeypatch) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    settings = SimulationSettings(0.05, 2e-3)
    law = LAWS["pdg"](arm)
    ran = simulate(arm, law, REFERENCE, settings)
    assert (ran.kernels, ran.kernels_reason) == ("generated", "")
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    ran = simulate(arm, law, REFERENCE, settings)
    assert (ran.kernels, ran.kernels_reason) == ("numeric", "PDRBF_KERNELS=numeric")
    ran = simulate(arm, law, REFERENCE, settings, native=False)
    assert (ran.kernels, ran.kernels_reason) == ("numeric", "the numpy fallback calls Pinocchio")


def paper_indices(name: str) -> dict[str, tuple[str, dict[str, float]]]:
    """Per controller of a paper experiment: its ABA (metrics.json's ``kernels``) and every
    number of its aggregate and per-joint indices, by name."""
    run = run_experiment(Experiment.load(PAPER / f"{name}.toml"))
    out = {}
    for controller, entry in run.metrics_dict()["controllers"].items():
        numbers = {
            f"{where}.{key}": float(value)
            for where, table in [("aggregate", entry["aggregate"])]
            + [(f"joint{j}", joint) for j, joint in enumerate(entry["joints"])]
            for key, value in table.items()
            if isinstance(value, int | float)
        }
        out[controller] = (entry["kernels"], numbers)
    return out


#: The runs whose indices round-off moves by more than the bound (see roundoff.py): compared
#: by their round-off ensembles instead.
CHAOTIC = {("sinusoid", "pdg_rbfnn")}


@pytest.mark.parametrize("name", ["step", "sinusoid", "disturbance", "uncertainty"])
def test_the_paper_experiments_give_the_same_indices(
    generated: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    ours = paper_indices(name)
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    theirs = paper_indices(name)
    assert ours.keys() == theirs.keys()
    for controller, (kernel, numbers) in ours.items():
        other_kernel, expected = theirs[controller]
        assert (kernel, other_kernel) == ("generated", "numeric")
        if (name, controller) in CHAOTIC:
            continue
        assert numbers.keys() == expected.keys()
        assert "aggregate.itae" in numbers
        for key, value in expected.items():
            assert abs(numbers[key] - value) <= INDEX_RELATIVE * abs(value), (controller, key)


def test_the_chaotic_sinusoid_run_overlaps_its_round_off_ensemble(
    generated: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    experiment = Experiment.load(PAPER / "sinusoid.toml")
    ours = roundoff_ensemble(experiment, "pdg_rbfnn", members=6)
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    theirs = roundoff_ensemble(experiment, "pdg_rbfnn", members=6)
    for key in ("itae", "ise", "iae", "rmse"):
        a, b = ours.index(key), theirs.index(key)
        assert a.defined
        assert b.defined
        assert a.low <= b.high, key  # the two ranges overlap
        assert b.low <= a.high, key
