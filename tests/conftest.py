"""Shared fixtures. The paper's closed-form dynamics live in ``paper_equations.py``."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pdrbf_pin.model import ArmModel

REPO = Path(__file__).resolve().parent.parent
PAPER_URDF = REPO / "urdf" / "arm2dof.urdf"
TABLE7_URDF = REPO / "urdf" / "arm2dof_table7.urdf"


@pytest.fixture(scope="session")
def paper_arm() -> ArmModel:
    return ArmModel.from_urdf(PAPER_URDF)


@pytest.fixture(scope="session")
def table7_arm() -> ArmModel:
    return ArmModel.from_urdf(TABLE7_URDF)


@pytest.fixture(scope="session")
def kernel_cache(request: pytest.FixtureRequest) -> Path:
    """Where the tests' generated kernels live: ``PDRBF_KERNEL_CACHE`` when set (``make``
    builds the tracer and the tests' arms there at install: ``pdrbf kernels``),
    else pytest's cache folder (built on first use, kept between sessions). Skipped where
    kernels cannot be built, failed instead under ``PDRBF_REQUIRE_NATIVE=1``."""
    from pdrbf_pin.kernels import build

    given = os.environ.get("PDRBF_KERNEL_CACHE")
    folder = Path(given) if given else Path(request.config.cache.mkdir("pdrbf-kernels"))
    try:
        build.find_toolchain()
    except build.BuildFailure as failure:
        if os.environ.get("PDRBF_REQUIRE_NATIVE") == "1":
            pytest.fail(f"generated kernels required (PDRBF_REQUIRE_NATIVE=1): {failure}")
        pytest.skip(f"generated kernels unavailable: {failure}")
    return folder


@pytest.fixture(autouse=True, scope="session")
def _tests_kernel_cache(request: pytest.FixtureRequest) -> None:
    """The generated kernels are the default dynamics: every test (and the ``pdrbf``
    subprocesses it starts) finds or builds them in the tests' folder, never in the user's
    cache: ``PDRBF_KERNEL_CACHE`` when set (``make``), else pytest's cache folder."""
    if not os.environ.get("PDRBF_KERNEL_CACHE"):
        os.environ["PDRBF_KERNEL_CACHE"] = str(request.config.cache.mkdir("pdrbf-kernels"))


@pytest.fixture
def numeric_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    """``PDRBF_KERNELS=numeric`` for a test that compares the extension with the numpy
    fallback or with Pinocchio called from Python bit for bit: those are numeric
    Pinocchio, so the extension must be too. The generated path is compared with them to
    round-off instead (tests/test_generated_plant.py, tests/test_kernels.py)."""
    monkeypatch.setenv("PDRBF_KERNELS", "numeric")


def pdrbf(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """The real ``pdrbf`` entry point in a subprocess: status and streams as a user sees them."""
    return subprocess.run(
        [sys.executable, "-m", "pdrbf_pin.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        check=False,
    )


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (another process may take it before it is bound:
    servers that must not fail retry, see test_viewer.serve)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])
