"""Generated kernels (pdrbf_pin.kernels): Pinocchio's ABA, RNEA and gravity traced on
casadi::SX and compiled per tree agree with numeric Pinocchio; the cache rebuilds corrupt or
stale entries; the numeric path stands in when a build is impossible or asked for.

The kernels live in the ``kernel_cache`` fixture's folder (conftest.py): ``make`` builds the
tracer (minutes, once per Pinocchio and CasADi release) and the tests' arms there at install;
outside ``make``, pytest's cache folder, built on first use. Without CasADi the generated tests are skipped,
unless ``PDRBF_REQUIRE_NATIVE=1`` (CI), where they fail.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_URDF, TABLE7_URDF, pdrbf

from pdrbf_pin import kernels
from pdrbf_pin.errors import ConfigError, SimulationError
from pdrbf_pin.kernels import build
from pdrbf_pin.model import ROBOTS, ArmModel

#: The issue's bound on the generated kernels' disagreement with numeric Pinocchio.
RELATIVE = 1e-12
STATES = 100


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """Largest over rows of ‖actual - expected‖∞ / max(‖expected‖∞, 1e-300)."""
    scale = np.maximum(np.abs(expected).max(axis=1), 1e-300)
    return float((np.abs(actual - expected).max(axis=1) / scale).max())


@pytest.fixture(autouse=True)
def fresh_table(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Each test sees kernels loaded under its own settings, not an earlier test's."""
    monkeypatch.delenv("PDRBF_KERNELS", raising=False)
    saved = dict(kernels._loaded)
    kernels._loaded.clear()
    yield
    kernels._loaded.clear()
    kernels._loaded.update(saved)


@pytest.fixture
def cached(kernel_cache: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(kernel_cache))
    return kernel_cache


def arm_named(name: str) -> ArmModel:
    if name == "arm2dof":
        return ArmModel.from_urdf(PAPER_URDF)
    if name == "arm2dof_table7":
        return ArmModel.from_urdf(TABLE7_URDF)
    return ArmModel.from_robot(name)


def seeded_states(arm: ArmModel, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = np.array([arm.sample_configuration(rng) for _ in range(STATES)])
    return q, rng.uniform(-2.0, 2.0, q.shape), rng.uniform(-10.0, 10.0, q.shape)


def check_agreement(arm: ArmModel, found: kernels.Kernels, seed: int) -> None:
    """ddq, τ and G of ``found`` against ArmModel's numeric Pinocchio at seeded states."""
    q, v, u = seeded_states(arm, seed)
    p = kernels.parameters(arm.model, arm.damping)
    rows = range(STATES)
    ddq = np.array([arm.forward_dynamics(q[i], v[i], u[i]) for i in rows])
    tau = np.array([arm.inverse_dynamics(q[i], v[i], u[i]) for i in rows])
    g = np.array([arm.gravity(q[i]) for i in rows])
    assert relative_error(found.aba(q, v, u, p), ddq) <= RELATIVE
    assert relative_error(found.rnea(q, v, u, p), tau) <= RELATIVE
    assert relative_error(found.gravity(q, p), g) <= RELATIVE


@pytest.mark.parametrize("name", ["arm2dof", "arm2dof_table7", *ROBOTS])
def test_generated_kernels_agree_with_numeric_pinocchio(cached: Path, name: str) -> None:
    arm = arm_named(name)
    found = kernels.load(arm.model)
    assert (found.path, found.reason) == ("generated", "")
    check_agreement(arm, found, seed=18)


def test_one_kernel_serves_perturbed_plants_row_by_row(cached: Path) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    heavier = arm.perturbed({"link2.mass": 1.4, "joint2.origin_x": 1.2})
    found = kernels.load(arm.model)
    assert kernels.load(heavier.model) is found  # same tree: same kernel
    q, v, u = seeded_states(arm, seed=3)
    p = np.array([kernels.parameters(m.model, m.damping) for m in (arm, heavier) * (STATES // 2)])
    ddq = np.array(
        [(arm, heavier)[i % 2].forward_dynamics(q[i], v[i], u[i]) for i in range(STATES)]
    )
    assert relative_error(found.aba(q, v, u, p), ddq) <= RELATIVE
    # The perturbation matters: the nominal parameters give other accelerations.
    nominal = found.aba(q, v, u, kernels.parameters(arm.model, arm.damping))
    assert relative_error(nominal[1::2], ddq[1::2]) > 1e-3


def test_numeric_path_on_request_agrees_too(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    arm = ArmModel.from_robot("ur5")
    found = kernels.load(arm.model)
    assert (found.path, found.reason) == ("numeric", "PDRBF_KERNELS=numeric")
    check_agreement(arm, found, seed=5)


def test_no_compiler_falls_back_once_or_fails_when_generated_is_required(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))  # no g++, no gcc
    arm = ArmModel.from_urdf(PAPER_URDF)
    lines: list[str] = []
    found = kernels.load(arm.model, progress=lines.append)
    assert found.path == "numeric"
    assert found.reason == "no C++ compiler (g++) on PATH"
    assert kernels.load(arm.model) is found  # decided once per process and tree
    assert lines == []
    check_agreement(arm, found, seed=7)
    kernels._loaded.clear()
    monkeypatch.setenv("PDRBF_KERNELS", "generated")
    with pytest.raises(SimulationError, match=r"PDRBF_KERNELS: generated kernels asked for"):
        kernels.load(arm.model)


def test_unknown_mode_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PDRBF_KERNELS", "fast")
    with pytest.raises(ConfigError, match=r"PDRBF_KERNELS: expected one of auto, generated"):
        kernels.load(ArmModel.from_urdf(PAPER_URDF).model)


def test_wrong_shapes_are_refused(cached: Path) -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    found = kernels.load(arm.model)
    p = kernels.parameters(arm.model, arm.damping)
    with pytest.raises(SimulationError, match=r"q: expected shape \(rows, 2\), got \(4, 3\)"):
        found.gravity(np.zeros((4, 3)), p)
    with pytest.raises(SimulationError, match=r"p: expected shape \(28,\) or \(4, 28\)"):
        found.gravity(np.zeros((4, 2)), p[:-1])


def seeded_cache(kernel_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh cache holding the built tracer only (its build takes minutes)."""
    for tracer in kernel_cache.glob("tracer-*"):
        shutil.copytree(tracer, tmp_path / tracer.name)
    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("damage", ["corrupt", "stale"])
def test_damaged_cache_entries_are_rebuilt(
    kernel_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, damage: str
) -> None:
    root = seeded_cache(kernel_cache, tmp_path, monkeypatch)
    arm = ArmModel.from_urdf(TABLE7_URDF)
    found = build.versions()
    digest = build.tree_digest(arm.model, found)
    # Built, never loaded in this process (the loader would keep a loaded file's mapping).
    path = build.build_kernel(arm.model, digest, found, None)
    assert path == root / f"kernel-{digest}" / "kernel.so"
    if damage == "corrupt":
        path.write_bytes(b"\x7fELF truncated")
    else:  # a whole kernel of another tree under this digest
        other = ArmModel.from_robot("ur5")
        other_path = build.build_kernel(other.model, build.tree_digest(other.model), found, None)
        shutil.copyfile(other_path, path)
    lines: list[str] = []
    loaded = kernels.load(arm.model, progress=lines.append)
    assert (loaded.path, loaded.digest) == ("generated", digest)
    assert lines == ["generating the dynamics kernels for this arm's tree (2 joints)"]
    check_agreement(arm, loaded, seed=11)


def test_digest_names_the_tree_not_its_masses_or_lengths() -> None:
    arm = ArmModel.from_urdf(PAPER_URDF)
    found = build.versions()
    digest = build.tree_digest(arm.model, found)
    perturbed = arm.perturbed({"link2.mass": 2.0, "joint2.origin_x": 0.7})
    assert build.tree_digest(perturbed.model, found) == digest
    assert build.tree_digest(ArmModel.from_robot("ur5").model, found) != digest
    assert build.tree_digest(arm.model, {**found, "casadi": "0.0"}) != digest


def test_the_cli_builds_kernels_ahead_and_names_a_bad_arm(cached: Path) -> None:
    built = pdrbf("kernels", str(PAPER_URDF))
    assert built.returncode == 0, built.stderr
    assert f"generated kernels in {cached}" in built.stdout
    wrong = pdrbf("kernels", "ur55")
    assert wrong.returncode == 2
    assert len(wrong.stderr.strip().splitlines()) == 1
    assert "unknown robot 'ur55' (did you mean 'ur5'?)" in wrong.stderr


def test_a_failed_tracer_build_is_recorded_and_retried_by_the_cli(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A tracer that did not build is not tried again by every process (minutes each): its
    failure is recorded beside it; ``pdrbf kernels`` removes the record and tries again."""
    from click.testing import CliRunner

    from pdrbf_pin.cli import main

    monkeypatch.setenv("PDRBF_KERNEL_CACHE", str(tmp_path))
    found = build.versions()

    def broken(*args: object) -> None:
        raise build.BuildFailure("compiling the kernel tracer failed: error: broken")

    monkeypatch.setattr(build, "_compile_tracer", broken)
    arm = ArmModel.from_urdf(PAPER_URDF)
    first = kernels.load(arm.model)
    assert (first.path, first.reason) == (
        "numeric",
        "compiling the kernel tracer failed: error: broken",
    )
    assert build.failure_marker(found).read_text().strip() == first.reason
    assert not list(tmp_path.glob("tracer-*/"))  # no half-built entry left
    kernels._loaded.clear()  # as a new process would
    again = kernels.load(arm.model)
    assert again.reason == f"{first.reason} (an earlier try; `pdrbf kernels` tries again)"
    tried: list[bool] = []

    def tracer(*args: object) -> None:
        tried.append(build.failure_marker(found).exists())
        raise build.BuildFailure("still broken")

    monkeypatch.setattr(build, "tracer", tracer)
    result = CliRunner().invoke(main, ["kernels"])
    assert result.exit_code == 1
    assert tried == [False]  # the record was removed before the new try
    assert "the numeric path serves: still broken" in result.output


def test_the_cli_says_which_dynamics_once(
    kernel_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """First use of an arm: a progress line while its kernels build, then nothing more; the
    numeric path: one note naming the arm and why."""
    seeded_cache(kernel_cache, tmp_path / "cache", monkeypatch)
    step = Path(__file__).resolve().parent.parent / "experiments" / "paper" / "step.toml"
    arguments = ["run", str(step), "--set", "duration=0.05", "--no-figures", "--force"]
    first = pdrbf(*arguments, "--out", str(tmp_path / "a"))
    assert first.returncode == 0, first.stderr
    assert "pdrbf: generating the dynamics kernels for this arm's tree (2 joints)" in first.stderr
    assert "numeric Pinocchio" not in first.stderr
    again = pdrbf(*arguments, "--out", str(tmp_path / "b"))
    assert "generating" not in again.stderr
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")
    numeric = pdrbf(*arguments, "--out", str(tmp_path / "c"))
    assert numeric.returncode == 0, numeric.stderr
    notes = [line for line in numeric.stderr.splitlines() if "numeric Pinocchio" in line]
    assert notes == ["pdrbf: note: dynamics of arm2dof: numeric Pinocchio (PDRBF_KERNELS=numeric)"]
