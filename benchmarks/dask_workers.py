"""Throughput of a Monte Carlo sweep on a Dask cluster: two workers against one.

Starts a scheduler and single-threaded workers (``dask worker`` processes, as a cluster
would), runs the same sweep of the paper's step experiment (every inertial parameter, link
length and damping perturbed by up to ±20 %, each sample from its own seed) on one worker
and on two, in alternation (1, 2, 2, 1 ...: the machine's drift falls on both), and prints
the wall times and their ratio. Each cluster is warmed first (the compiled loop loaded in
every worker). The tables of every sweep are compared: they must be identical.

    python benchmarks/dask_workers.py [--count 2000] [--duration 1.0] [--rounds 2]

Last stdout line: a JSON object (``speedup``: one worker's median time / two workers').
"""

from __future__ import annotations

import argparse
import contextlib
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from pdrbf_pin.executors import DaskExecutor
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.sweeps import montecarlo

STEP = Path(__file__).resolve().parent.parent / "experiments" / "paper" / "step.toml"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def quiet(command: list[str]) -> subprocess.Popen[bytes]:
    """``command`` started with its output discarded (Dask's processes log a lot)."""
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@contextlib.contextmanager
def cluster(workers: int) -> Iterator[DaskExecutor]:
    """A scheduler and ``workers`` single-threaded worker processes, and a client."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    python = [sys.executable, "-m"]
    scheduler = [*python, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                 str(port), "--no-dashboard"]  # fmt: skip
    worker = [*python, "distributed.cli.dask_worker", address, "--nthreads", "1",
              "--no-dashboard", "--no-nanny"]  # fmt: skip
    processes = [quiet(scheduler)]
    try:
        processes += [quiet(worker) for _ in range(workers)]
        deadline = time.monotonic() + 60.0
        while True:
            with contextlib.suppress(Exception):
                executor = DaskExecutor(address, quiet=True)
                break
            if time.monotonic() > deadline:
                raise RuntimeError("the scheduler did not start")
            time.sleep(0.2)
        with executor:
            while len(executor._client.scheduler_info()["workers"]) < workers:
                if time.monotonic() > deadline:
                    raise RuntimeError("the workers did not start")
                time.sleep(0.2)
            yield executor
    finally:
        for process in reversed(processes):
            process.kill()
            process.wait()


def sweep(
    setup: object, executor: DaskExecutor, count: int, batch: int
) -> tuple[float, float, str]:
    """Wall time [s] of one sweep, of its simulations alone (from the start to the last
    batch received, without the summary and figure written after), and its table."""
    with tempfile.TemporaryDirectory() as folder:
        last = 0.0

        def received(_: int) -> None:
            nonlocal last
            last = time.perf_counter()

        start = time.perf_counter()
        montecarlo(
            setup,  # type: ignore[arg-type]
            count=count,
            fraction=0.2,
            seed=0,
            out_dir=Path(folder) / "mc",
            executor=executor,
            batch_size=batch,
            progress=received,
        )
        elapsed = time.perf_counter() - start
        return elapsed, last - start, (Path(folder) / "mc" / "samples.csv").read_text()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000, help="plants per sweep")
    parser.add_argument("--duration", type=float, default=1.0, help="[s] per run")
    parser.add_argument("--batch-size", type=int, default=50, help="plants per task")
    parser.add_argument("--rounds", type=int, default=2, help="sweeps per worker count")
    args = parser.parse_args()
    setup = Experiment.load(STEP, [f"duration={args.duration}"]).build()
    times: dict[int, list[float]] = {1: [], 2: []}
    simulating: dict[int, list[float]] = {1: [], 2: []}
    tables: set[str] = set()
    order = [1, 2, 2, 1] * ((args.rounds + 1) // 2)
    for workers in order[: 2 * args.rounds]:
        with cluster(workers) as executor:
            sweep(setup, executor, 4 * workers, 1)  # warm: every worker loads the loop
            elapsed, simulated, table = sweep(setup, executor, args.count, args.batch_size)
        times[workers].append(elapsed)
        simulating[workers].append(simulated)
        tables.add(table)
        print(f"{workers} worker(s): {elapsed:.2f} s ({simulated:.2f} s simulating)", flush=True)
    one, two = statistics.median(times[1]), statistics.median(times[2])
    one_sim, two_sim = statistics.median(simulating[1]), statistics.median(simulating[2])
    result = {
        "plants": args.count,
        "duration_s": args.duration,
        "one_worker_s": round(one, 3),
        "two_workers_s": round(two, 3),
        "speedup": round(one / two, 3),
        "simulation_speedup": round(one_sim / two_sim, 3),
        "tables_identical": len(tables) == 1,
    }
    print(
        f"speedup of two workers over one: {one / two:.2f}× for the whole sweep, "
        f"{one_sim / two_sim:.2f}× for its simulations"
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
