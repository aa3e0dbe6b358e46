"""Results directories and cluster tasks that carry their files: a moved results directory
still plots, compares, plays back, verifies and reruns; a worker that cannot read the
client's files runs the sweep (pdrbf_pin.experiments.portable)."""

from __future__ import annotations

import contextlib
import os
import pickle
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import PAPER_URDF, REPO, free_port, pdrbf

from pdrbf_pin._io import OutputError
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.executors import DaskExecutor, SerialExecutor
from pdrbf_pin.experiments import Experiment, PortableExperiment, run_task
from pdrbf_pin.experiments.portable import input_cache
from pdrbf_pin.experiments.runner import ControllerTask
from pdrbf_pin.sweeps import montecarlo

CONTROLLER = '''
import numpy as np
from pdrbf_pin.controllers import Controller

class MyPD(Controller):
    """τ = K_p e + K_d ė [N·m]."""

    def __init__(self, nominal, kp=(60.0, 20.0), kd=(8.0, 4.0)):
        super().__init__(nominal.n)
        self.kp, self.kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)

    def _torque(self, q, v, q_d, v_d, a_d):
        return self.kp * (q_d - q) + self.kd * (v_d - v)
'''

EXPERIMENT = """
name = "mine"
duration = 0.5
[plant]
urdf = "arm.urdf"
set = { link2 = { mass = 1.2 } }
[nominal]
urdf = "arm.urdf"
[reference]
kind = "step"
amplitude = [0.5, 0.3]
step_time = [0.0, 0.2]
[controllers.pdg]
kp = [49.8072, 18.4379]
kd = [16.0914, 19.6671]
[controllers.mine]
type = "custom"
class = "lib/my_controllers.py:MyPD"
"""


@pytest.fixture
def study(tmp_path: Path) -> Path:
    """An experiment folder of the user's own: a URDF, a controller file, the experiment."""
    folder = tmp_path / "study"
    (folder / "lib").mkdir(parents=True)
    shutil.copy(PAPER_URDF, folder / "arm.urdf")
    (folder / "lib" / "my_controllers.py").write_text(CONTROLLER, encoding="utf-8")
    (folder / "mine.toml").write_text(EXPERIMENT, encoding="utf-8")
    return folder


def test_a_moved_results_directory_works_without_its_sources(study, tmp_path):
    first = pdrbf("run", str(study / "mine.toml"), "--out", "results/r", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    metrics = (tmp_path / "results" / "r" / "metrics.json").read_text()
    # Another machine: the results moved, the experiment's folder gone.
    moved = tmp_path / "elsewhere" / "copy"
    moved.parent.mkdir()
    shutil.move(tmp_path / "results" / "r", moved)
    shutil.rmtree(study)
    inputs = sorted(path.name for path in (moved / "inputs").iterdir())
    assert inputs == ["my_controllers.py", "plant.urdf"]  # one copy of the shared URDF
    commands = [
        ("plot", str(moved), "--out", "figures"),
        ("compare", str(moved), str(moved), "--out", "compared"),
        ("view", str(moved), "--html", "page.html"),
        ("verify", "energy", str(moved)),
        ("run", str(moved / "experiment.toml"), "--out", "rerun", "--no-figures"),
    ]
    for command in commands:
        done = pdrbf(*command, cwd=tmp_path / "elsewhere")
        assert done.returncode == 0, (command, done.stderr)
    assert "mine: ΔE" in pdrbf("verify", "energy", str(moved), cwd=tmp_path).stdout
    # The rerun of the moved experiment gives the same numbers as the original run.
    rerun = (tmp_path / "elsewhere" / "rerun" / "metrics.json").read_text()
    assert rerun == metrics


def test_an_edited_copy_is_refused_naming_it(study, tmp_path):
    done = pdrbf("run", str(study / "mine.toml"), "--out", "r", "--no-figures", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    copy = tmp_path / "r" / "inputs" / "plant.urdf"
    copy.write_text(copy.read_text().replace('value="1.0"', 'value="1.5"', 1))
    again = pdrbf("run", str(tmp_path / "r" / "experiment.toml"), "--out", "r2", cwd=tmp_path)
    assert again.returncode == 2
    (line,) = [x for x in again.stderr.splitlines() if not x.startswith("pdrbf: note:")]
    assert line.startswith(f"pdrbf: error: {tmp_path / 'r' / 'experiment.toml'}: plant.sha256: ")
    assert "inputs/plant.urdf does not match its recorded SHA-256" in line
    assert not (tmp_path / "r2").exists()
    # Naming another URDF drops the digest recorded for the old one.
    other = pdrbf(
        "run", str(tmp_path / "r" / "experiment.toml"), "--set", f"plant.urdf={PAPER_URDF}",
        "--set", f"nominal.urdf={PAPER_URDF}", "--out", "r3", "--no-figures", cwd=tmp_path,
    )  # fmt: skip
    assert other.returncode == 0, other.stderr


def test_an_edited_controller_copy_is_refused(study, tmp_path):
    portable = PortableExperiment.of(Experiment.load(study / "mine.toml"))
    folder = tmp_path / "results"
    portable.write(folder)
    script = folder / "inputs" / "my_controllers.py"
    script.write_text(script.read_text() + "\n# edited\n")
    with pytest.raises(ConfigError, match=r"controllers\.mine.*does not match its recorded"):
        Experiment.load(folder / "experiment.toml").build()


def test_a_task_carries_its_files_and_no_client_path(study, tmp_path):
    experiment = Experiment.load(study / "mine.toml")
    portable = PortableExperiment.of(experiment)
    expected = run_task(ControllerTask(portable, "mine")).metrics.aggregate
    payload = pickle.dumps(ControllerTask(portable, "mine"))
    shutil.rmtree(study)  # the client's files are gone: the task does not need them
    # The client's folder appears only as names, never as a file a worker reads: the
    # experiment's source (for error messages) and, for the viewer, the folders where the
    # URDF's meshes were (plant and nominal).
    assert payload.count(str(study).encode()) == 3
    assert portable.raw["plant"]["package_dirs"] == [str(study)]
    assert portable.raw["plant"]["urdf"] == "inputs/plant.urdf"
    env = {**os.environ, "TMPDIR": str(tmp_path / "worker-tmp")}
    (tmp_path / "worker-tmp").mkdir()
    worker = subprocess.run(
        [sys.executable, "-c", "import pickle, sys; from pdrbf_pin.experiments import run_task; "
         "print(run_task(pickle.loads(sys.stdin.buffer.read())).metrics.aggregate.itae)"],
        input=payload, capture_output=True, cwd=tmp_path / "worker-tmp", env=env, check=False,
    )  # fmt: skip
    assert worker.returncode == 0, worker.stderr.decode()
    assert float(worker.stdout) == expected.itae


def test_a_worker_on_the_other_dynamics_path_refuses_to_run(study):
    """A task carries its client's dynamics (generated kernels or numeric Pinocchio); a
    worker on the other path (no compiler there, another PDRBF_KERNELS) stops with one line
    instead of mixing into the client's table runs that agree to round-off only."""
    from dataclasses import replace

    from pdrbf_pin.errors import SimulationError
    from pdrbf_pin.experiments.portable import portable_setup
    from pdrbf_pin.plant import dynamics_path

    setup = Experiment.load(study / "mine.toml").build()
    portable = portable_setup(setup, "a Monte Carlo sweep")
    here = dynamics_path(setup.plant.model)
    assert portable.dynamics == here
    assert portable.setup().plant.n == 2  # the same path: it runs
    other = "numeric" if here == "generated" else "generated"
    with pytest.raises(
        SimulationError,
        match=rf"mine\.toml: this worker's dynamics are {here}, the runs' are {other}; .*"
        "PDRBF_KERNELS",
    ):
        replace(portable, dynamics=other).setup()


def test_a_corrupt_cache_entry_is_rewritten(study, tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    portable = PortableExperiment.of(Experiment.load(study / "mine.toml"))
    folder = input_cache(portable)
    assert folder.is_relative_to(tmp_path)
    cached = folder / "inputs" / "plant.urdf"
    cached.write_text("<robot name='broken'/>")
    assert input_cache(portable) == folder
    assert cached.read_bytes() == (study / "arm.urdf").read_bytes()
    # A cache folder others may write to is refused, never used (its files are imported).
    os.chmod(folder.parent, 0o777)
    with pytest.raises(OutputError, match=r"pdrbf-inputs-\d+: is not a private folder"):
        input_cache(portable)
    os.chmod(folder.parent, 0o700)


# ---------------------------------------------------------------------------- a real cluster


NOBODY = 65534


def _as_nobody() -> list[str]:
    """The command prefix that runs a process as user ``nobody``, or a skip reason."""
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root and setpriv to start workers as another user")
    prefix = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
    probe = subprocess.run(
        [*prefix, sys.executable, "-c", "import pdrbf_pin, distributed"],
        capture_output=True, check=False,
    )  # fmt: skip
    if probe.returncode != 0:
        pytest.skip(f"user nobody cannot run this Python: {probe.stderr.decode()[-200:]}")
    return prefix


@contextlib.contextmanager
def cluster(workers: int, home: Path) -> Iterator[str]:
    """A Dask scheduler (this user) and ``workers`` single-threaded workers run as user
    ``nobody`` in their own working directory, which cannot read this user's files."""
    prefix = _as_nobody()
    home.mkdir(mode=0o777)
    os.chmod(home, 0o777)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    # The workers' own kernel cache, seeded with the tests' tracer (building it takes
    # minutes; each worker then generates the arm's kernel itself, as a fresh worker does).
    kernels = home / "kernels"
    kernels.mkdir()
    for tracer in Path(os.environ["PDRBF_KERNEL_CACHE"]).glob("tracer-*/"):
        shutil.copytree(tracer, kernels / tracer.name)
    for folder in [kernels, *kernels.rglob("*")]:
        os.chmod(folder, 0o777 if folder.is_dir() else 0o755)
    env = {
        "PATH": os.environ.get("PATH", ""),
        "HOME": str(home),
        "TMPDIR": str(home),
        "NUMBA_CACHE_DIR": str(home / "numba"),
        "PDRBF_KERNEL_CACHE": str(kernels),
        "OMP_NUM_THREADS": "1",
        # The client's dynamics path: a worker on the other one refuses its tasks (CI runs
        # the suite once more with PDRBF_KERNELS=numeric).
        **{
            name: os.environ[name]
            for name in ("PDRBF_KERNELS", "PDRBF_NATIVE")
            if name in os.environ
        },
    }
    scheduler = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                 "--port", str(port), "--no-dashboard"]  # fmt: skip
    processes = [subprocess.Popen(scheduler, **quiet)]
    try:
        for index in range(workers):
            worker = [*prefix, sys.executable, "-m", "distributed.cli.dask_worker", address,
                      "--nthreads", "1", "--no-dashboard", "--no-nanny", "--local-directory",
                      str(home / f"worker{index}")]  # fmt: skip
            processes.append(subprocess.Popen(worker, cwd=home, env=env, **quiet))
        yield address
    finally:
        for process in reversed(processes):
            process.kill()
            process.wait()
        shutil.rmtree(home, ignore_errors=True)


@pytest.mark.filterwarnings("ignore:Mismatched versions found")  # nobody may run another 3.11
def test_workers_that_cannot_read_the_experiment_run_the_sweep(study, tmp_path):
    os.chmod(tmp_path, 0o700)  # the experiment's folder: nobody else may read it
    setup = Experiment.load(study / "mine.toml", ["duration=0.1"]).build()
    local = montecarlo(
        setup, count=2000, fraction=0.2, seed=3, out_dir=tmp_path / "local",
        executor=SerialExecutor(), batch_size=100,
    )  # fmt: skip
    with cluster(2, Path(f"/tmp/pdrbf-nobody-{os.getpid()}")) as address:
        deadline = time.monotonic() + 60
        with DaskExecutor(address, quiet=True) as executor:
            while len(executor._client.scheduler_info()["workers"]) < 2:
                assert time.monotonic() < deadline, "the workers did not start"
                time.sleep(0.2)
            remote = montecarlo(
                setup, count=2000, fraction=0.2, seed=3, out_dir=tmp_path / "remote",
                executor=executor, batch_size=100,
            )  # fmt: skip
    assert remote.rows == local.rows
    assert (tmp_path / "remote" / "summary.md").read_text() == (
        tmp_path / "local" / "summary.md"
    ).read_text()
    assert not any(row[f"{name}.diverged"] for row in remote.rows for name in ("pdg", "mine"))


def test_the_shipped_examples_are_portable():
    example = REPO / "experiments" / "examples" / "custom_controller.toml"
    portable = PortableExperiment.of(Experiment.load(example))
    assert {name for name, _ in portable.files} == {
        "plant.urdf",
        "my_controllers.py",
        "more_controllers.py",
    }
    assert portable.raw["plant"]["urdf"] == "inputs/plant.urdf"
