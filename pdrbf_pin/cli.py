"""The ``pdrbf`` command. It parses, calls the library, prints, and maps errors to exit 2.

Only this module imports click and only this module prints or exits.
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from .errors import PdrbfError

F = TypeVar("F", bound=Callable[..., Any])

#: Exit status for bad input (files, fields, values), as for click's usage errors.
EXIT_BAD_INPUT = 2
#: Exit status of a check that ran and failed.
EXIT_CHECK_FAILED = 1


def _fail(message: str) -> None:
    click.echo(f"pdrbf: error: {message}", err=True)
    sys.exit(EXIT_BAD_INPUT)


def handle_errors(function: F) -> F:
    """Turn the toolkit's errors (and a user's Ctrl-C) into one line on stderr, exit 2."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return function(*args, **kwargs)
        except PdrbfError as exc:
            _fail(str(exc))
        except KeyboardInterrupt:
            _fail("interrupted")

    return wrapper  # type: ignore[return-value]


@functools.cache
def _note_engine() -> None:
    """Say once, on stderr, when simulations run without the compiled plant step."""
    from .plant import NATIVE, native_status

    if not NATIVE:
        click.echo(f"pdrbf: note: plant step: {native_status()} (slower)", err=True)


def _executor(jobs: int | None, dask: str | None, default_jobs: int) -> Any:
    """The executor of ``--jobs`` / ``--dask``: local processes (``default_jobs`` unless
    ``--jobs`` says; 1 runs in this process) or a Dask scheduler (``--jobs``: the workers of
    a ``local`` cluster, default all cores)."""
    from .executors import make_executor

    _note_engine()
    if dask is None:
        return make_executor(default_jobs if jobs is None else jobs)
    return make_executor(jobs, dask)


def _load_arm(urdf: str | None, robot: str | None) -> Any:
    from .model import ArmModel

    if urdf is None and robot is None:
        urdf = str(Path(__file__).resolve().parent.parent / "urdf" / "arm2dof.urdf")
    if urdf is not None and robot is not None:
        raise click.UsageError("give --urdf or --robot, not both")
    return ArmModel.load(urdf=urdf, robot=robot)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="pdrbf-pin")
def main() -> None:
    """Adaptive PD+G and RBF-network control of robot manipulators, on Pinocchio."""


@main.command("robots")
def robots_command() -> None:
    """List the example-robot-data robots usable by name."""
    from .model import ROBOTS

    for entry in ROBOTS.values():
        click.echo(f"{entry.name:<16} {entry.description}")


# ---------------------------------------------------------------------------- verify


@main.group("verify")
def verify_group() -> None:
    """Numerical checks of the dynamics properties the paper relies on."""


@verify_group.command("skew")
@click.option("--urdf", type=str, default=None, help="URDF file of the arm.")
@click.option("--robot", type=str, default=None, help="example-robot-data name (see `robots`).")
@click.option("--samples", type=int, default=100, show_default=True, help="Random states.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--speed", type=float, default=2.0, show_default=True, help="Max |q̇| [rad/s].")
@click.option("--tolerance", type=float, default=1e-6, show_default=True)
@click.option(
    "--demo-counterexample",
    is_flag=True,
    help="Also check a valid but non-skew-compatible C′ (C′q̇ = Cq̇) and show it is rejected.",
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON only.")
@handle_errors
def verify_skew(
    urdf: str | None,
    robot: str | None,
    samples: int,
    seed: int,
    speed: float,
    tolerance: float,
    demo_counterexample: bool,
    as_json: bool,
) -> None:
    """Check that Ḋ - 2C is skew-symmetric (Ḋ by finite differences, independent of C).

    Exit 0 when every residual is within tolerance, 1 when not.
    """
    from .verification import check_skew_symmetry, counterexample_coriolis

    arm = _load_arm(urdf, robot)
    report = check_skew_symmetry(arm, samples=samples, seed=seed, speed=speed, tolerance=tolerance)
    reports = [report]
    if demo_counterexample:
        reports.append(
            check_skew_symmetry(
                arm,
                samples=samples,
                seed=seed,
                speed=speed,
                tolerance=tolerance,
                coriolis=counterexample_coriolis(arm),
                label="counterexample",
            )
        )
    if as_json:
        payload: dict[str, Any] = {"pinocchio": report.to_dict()}
        if demo_counterexample:
            payload["counterexample"] = reports[1].to_dict()
        click.echo(json.dumps(payload, indent=2))
    else:
        click.echo(
            f"{arm.name}: {arm.n} DOF, {samples} states (seed {seed}, |q̇| ≤ {speed:g} rad/s), "
            f"Ḋ by 4th-order central differences (step {report.fd_step:.2e})"
        )
        for item in reports:
            verdict = "PASS" if item.passed else "FAIL"
            click.echo(f"  C = {item.coriolis}: {verdict} (tolerance {item.tolerance:g})")
            click.echo(f"    max |xᵀ(Ḋ-2C)x|/(‖x‖²‖Ḋ‖) = {item.quadratic:.3e}")
            click.echo(f"    max ‖N+Nᵀ‖/‖Ḋ‖            = {item.antisymmetry:.3e}")
            click.echo(f"    max ‖Ḋ-(C+Cᵀ)‖/‖Ḋ‖        = {item.identity:.3e}")
            click.echo(f"    max ‖Ḋ_analytic-Ḋ_fd‖/‖Ḋ‖  = {item.analytic_vs_fd:.3e}")
        if demo_counterexample:
            rejected = not reports[1].passed
            click.echo(f"  counterexample {'rejected' if rejected else 'NOT rejected'}")
    if not report.passed or (demo_counterexample and reports[1].passed):
        sys.exit(EXIT_CHECK_FAILED)


@verify_group.command("energy")
@click.argument("results_dir", type=str)
@click.option("--tolerance", type=float, default=1e-4, show_default=True)
@click.option("--json", "as_json", is_flag=True)
@handle_errors
def verify_energy(results_dir: str, tolerance: float, as_json: bool) -> None:
    """Check ΔE = ∫q̇ᵀ(τ + τ_dist - Bq̇)dt along each run of RESULTS_DIR (exit 1 if not)."""
    from .experiments import load_results
    from .verification import energy_balance

    experiment, runs = load_results(results_dir)
    plant = experiment.build().plant
    reports = [energy_balance(run, plant, tolerance) for run in runs.values()]
    if as_json:
        click.echo(json.dumps({r.controller: r.to_dict() for r in reports}, indent=2))
    else:
        for r in reports:
            click.echo(
                f"{r.controller}: ΔE = {r.delta_energy:.6g} J, W_τ = {r.work_torque:.6g} J, "
                f"W_dist = {r.work_disturbance:.6g} J, dissipated = {r.dissipated:.6g} J; "
                f"relative residual {r.relative_residual:.2e} "
                f"({'PASS' if r.passed else 'FAIL'}, tolerance {r.tolerance:g})"
            )
    if not all(r.passed for r in reports):
        sys.exit(EXIT_CHECK_FAILED)


@verify_group.command("bound")
@click.argument("results_dir", type=str)
@click.option(
    "--controller", "names", multiple=True, help="Runs to check [default: learning ones]."
)
@click.option(
    "--window", type=float, default=0.5, show_default=True, help="Final share of the run."
)
@click.option("--json", "as_json", is_flag=True)
@handle_errors
def verify_bound(results_dir: str, names: tuple[str, ...], window: float, as_json: bool) -> None:
    """Evaluate the ultimate bound of eqs. (22)-(36) along the learning runs of RESULTS_DIR.

    Writes figures/bound_NAME.png (‖s(t)‖ against ε̄/λmin(K_d)). Exit 1 where ‖s‖ does not
    ultimately stay inside the bound.
    """
    from .bound import check_bound_in_results

    reports = check_bound_in_results(results_dir, names, window)
    if as_json:
        click.echo(json.dumps({r.controller: r.to_dict() for r in reports}, indent=2))
    else:
        for r in reports:
            s_verdict = "holds" if r.s_holds else "does NOT hold"
            e_verdict = "holds" if r.e_holds else "does NOT hold"
            click.echo(
                f"{r.controller}: ε̄ = {r.epsilon_bar:.4g} N·m (fit R² {r.fit_r2:.3f}); "
                f"‖s‖ bound {r.s_bound:.4g} rad/s, final max ‖s‖ {r.s_final_max:.4g} "
                f"({s_verdict}); ‖e‖ bound {r.e_bound:.4g} rad, final max ‖e‖ "
                f"{r.e_final_max:.4g} ({e_verdict}); inside {100 * r.inside_fraction:.1f} % "
                "of the run"
            )
        click.echo(f"figures: {Path(results_dir) / 'figures'}/bound_*.png")
    if not all(r.s_holds for r in reports):
        sys.exit(EXIT_CHECK_FAILED)


# ---------------------------------------------------------------------------- sweeps


@main.group("sweep")
def sweep_group() -> None:
    """Many runs of one experiment with one setting varied."""


@sweep_group.command("delay")
@click.argument("file", type=str)
@click.option("--max-ms", type=float, required=True, help="Largest delay [ms].")
@click.option("--step-ms", type=float, default=None, help="Delay step [ms; default T_c].")
@click.option("--threshold", type=float, default=2.0, show_default=True, help="ITAE × limit.")
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@click.option("--out", type=str, default=None, help="Folder [default: results/NAME_delay].")
@click.option("--jobs", type=int, default=None, help="Local processes [default: 2].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--json", "as_json", is_flag=True)
@handle_errors
def sweep_delay(
    file: str,
    max_ms: float,
    step_ms: float | None,
    threshold: float,
    overrides: tuple[str, ...],
    out: str | None,
    jobs: int | None,
    dask: str | None,
    as_json: bool,
) -> None:
    """For each controller of FILE, the largest sensor-to-actuator delay it tolerates."""
    from .experiments import Experiment
    from .sweeps import delay_sweep, save_delay_sweep

    setup = Experiment.load(file, overrides).build()
    with _executor(jobs, dask, default_jobs=2) as executor:
        sweep = delay_sweep(
            setup, max_ms=max_ms, step_ms=step_ms, threshold=threshold, executor=executor
        )
    target = Path(out) if out else Path("results") / f"{setup.name}_delay"
    figure = save_delay_sweep(sweep, target)
    if as_json:
        click.echo(json.dumps(sweep.to_dict(), indent=2))
        return
    for name in sweep.itae:
        margin = sweep.margin_ms(name)
        text = "none (fails without delay)" if margin is None else f"{margin:g} ms"
        click.echo(
            f"{name}: tolerates delays up to {text} (ITAE ≤ {threshold:g}× its delay-free value)"
        )
    for name, why in sweep.skipped.items():
        click.echo(f"{name}: skipped ({why})")
    click.echo(f"figure: {figure}")


@sweep_group.command("montecarlo")
@click.argument("file", type=str)
@click.option("--count", type=int, required=True, help="Plants to sample.")
@click.option("--perturb", "fraction", type=float, required=True, help="±P relative, in (0, 1).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=str, default=None, help="Folder [default: results/NAME_mc].")
@click.option("--batch-size", type=int, default=64, show_default=True, help="Runs in lock-step.")
@click.option("--jobs", type=int, default=None, help="Local processes [default: all cores].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--resume", is_flag=True, help="Keep samples already in OUT, run the rest.")
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@handle_errors
def sweep_montecarlo(
    file: str,
    count: int,
    fraction: float,
    seed: int,
    out: str | None,
    batch_size: int,
    jobs: int | None,
    dask: str | None,
    resume: bool,
    overrides: tuple[str, ...],
) -> None:
    """Every controller of FILE on COUNT plants with all parameters perturbed by ±P."""
    from .executors import make_executor
    from .experiments import Experiment
    from .sweeps import montecarlo, montecarlo_markdown

    setup = Experiment.load(file, overrides).build()
    target = Path(out) if out else Path("results") / f"{setup.name}_mc"
    _note_engine()
    with make_executor(jobs, dask) as executor:
        controllers = len(setup.controller_names)
        click.echo(
            f"{count} plants × {controllers} controllers on {executor.description}", err=True
        )
        with click.progressbar(
            length=count, label="plants", file=sys.stderr, show_eta=True
        ) as bar:
            result = montecarlo(
                setup,
                count=count,
                fraction=fraction,
                seed=seed,
                out_dir=target,
                executor=executor,
                batch_size=batch_size,
                resume=resume,
                progress=bar.update,
            )
    click.echo(montecarlo_markdown(result.summary()))
    click.echo(f"results: {target} (samples.csv, summary.json, summary.md, improvement.png)")


@main.command("tune")
@click.argument("file", type=str)
@click.option("--params", required=True, help="Comma-separated: kp, kd, alpha.")
@click.option("--objective", default="itae", show_default=True, help="itae, or itae:1,ise:10.")
@click.option("--controller", default=None, help="Controller to tune [default: the last].")
@click.option("--budget", type=int, default=200, show_default=True, help="About this many runs.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--spread", type=float, default=5.0, show_default=True, help="Search ×/÷ this.")
@click.option("--robust", type=int, default=0, show_default=True, help="Mean over N plants.")
@click.option("--perturb", type=float, default=0.2, show_default=True, help="±P with --robust.")
@click.option("--jobs", type=int, default=None, help="Local processes [default: all cores].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--out", type=str, default=None, help="Folder [default: results/NAME_tuned].")
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@handle_errors
def tune_command(
    file: str,
    params: str,
    objective: str,
    controller: str | None,
    budget: int,
    seed: int,
    spread: float,
    robust: int,
    perturb: float,
    jobs: int | None,
    dask: str | None,
    out: str | None,
    overrides: tuple[str, ...],
) -> None:
    """Tune gains of a controller of FILE by differential evolution; rerun with the best.

    With --robust N, each candidate is scored by its mean over N perturbed plants.
    """
    from .executors import make_executor
    from .experiments import Experiment, format_table, metrics_table, run_experiment, save_run
    from .tuning import tune

    setup = Experiment.load(file, overrides).build()
    name = controller or setup.controller_names[-1]
    names = [part.strip() for part in params.split(",") if part.strip()]
    bar = click.progressbar(length=budget, label="runs", file=sys.stderr, show_eta=True)
    _note_engine()
    with make_executor(jobs, dask) as executor, bar:
        result = tune(
            setup,
            controller=name,
            params=names,
            objective=objective,
            budget=budget,
            seed=seed,
            spread=spread,
            robust=robust,
            perturb=perturb,
            executor=executor,
            progress=bar.update,
        )
    target = Path(out) if out else Path("results") / f"{setup.name}_tuned"
    tuned = setup.with_overrides(result.overrides())
    run = run_experiment(tuned)
    save_run(run, target)
    from ._io import atomic_write_text

    atomic_write_text(target / "tuning.json", json.dumps(result.to_dict(), indent=2) + "\n")
    scores = f"{result.initial_score:.5g} -> {result.best_score:.5g}"
    click.echo(f"{name}: objective {objective} {scores} ({result.evaluations} runs)")
    for key in result.best:
        before = ", ".join(f"{v:.5g}" for v in result.initial[key])
        after = ", ".join(f"{v:.5g}" for v in result.best[key])
        click.echo(f"  {key}: [{before}] -> [{after}]")
    click.echo("best objective per generation: " + ", ".join(f"{v:.4g}" for v in result.history))
    click.echo(format_table(metrics_table(run)))
    click.echo(f"results: {target} (tuning.json, the rerun with the tuned gains)")


# ---------------------------------------------------------------------------- perturb


def _assignments(items: tuple[str, ...], option: str) -> dict[str, float]:
    from .errors import PerturbationError

    values: dict[str, float] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise PerturbationError(f"expected ELEMENT.PARAM=VALUE, got {item!r}", field=option)
        try:
            values[key.strip()] = float(text)
        except ValueError:
            raise PerturbationError(
                f"expected a number, got {text!r}", field=f"{option} {key}"
            ) from None
    return values


@main.command("perturb")
@click.argument("source", required=False, type=str)
@click.option("--out", "out", type=str, default=None, help="Output URDF (a folder with --random).")
@click.option("--spec", type=str, default=None, help="Perturbation spec file (TOML).")
@click.option("--set", "sets", multiple=True, help="ELEMENT.PARAM=VALUE, e.g. link1.mass=1.2")
@click.option(
    "--scale", "scales", multiple=True, help="ELEMENT.PARAM=FACTOR, e.g. joint1.damping=0.7"
)
@click.option("--random", "fraction", type=float, default=None, help="Uniform ±P relative draws.")
@click.option("--count", type=int, default=1, show_default=True, help="Samples with --random.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed with --random.")
@click.option("--lengths", is_flag=True, help="With --random, perturb link lengths too.")
@handle_errors
def perturb_command(
    source: str | None,
    out: str | None,
    spec: str | None,
    sets: tuple[str, ...],
    scales: tuple[str, ...],
    fraction: float | None,
    count: int,
    seed: int,
    lengths: bool,
) -> None:
    """Write a perturbed copy of the URDF SOURCE (overrides, scales, a spec, or random draws).

    Parameters are ELEMENT.PARAM: links have mass, com_x/y/z, ixx..izz; joints have damping,
    friction, origin_x/y/z (a joint's origin is the length of the link before it).
    """
    from .urdf_tools import (
        Perturbation,
        PerturbationSpec,
        RandomPerturbation,
        perturb_random,
        perturb_urdf,
    )

    if spec is not None:
        loaded = PerturbationSpec.load(spec)
        extra = Perturbation.from_tables(
            _assignments(sets, "--set"), _assignments(scales, "--scale")
        )
        merged = Perturbation(
            {**loaded.perturbation.values, **extra.values},
            {**loaded.perturbation.scales, **extra.scales},
        )
        target = Path(out) if out else loaded.output
        values = perturb_urdf(source or loaded.source, target, merged, note=loaded.note)
        click.echo(f"wrote {target} ({len(values)} parameters changed)")
        return
    if source is None:
        raise click.UsageError("give SOURCE (or --spec)")
    if out is None:
        raise click.UsageError("give --out")
    if fraction is not None:
        if sets or scales:
            raise click.UsageError("--random does not combine with --set/--scale")
        rows = perturb_random(
            source,
            out,
            RandomPerturbation(fraction, include_lengths=lengths),
            count=count,
            seed=seed,
        )
        click.echo(f"wrote {len(rows)} URDFs and manifest.csv/json to {out}")
        return
    perturbation = Perturbation.from_tables(
        _assignments(sets, "--set"), _assignments(scales, "--scale")
    )
    values = perturb_urdf(source, out, perturbation)
    for key, value in values.items():
        click.echo(f"  {key} = {value:g}")
    click.echo(f"wrote {out}")


# ---------------------------------------------------------------------------- run


@main.command("run")
@click.argument("file", type=str)
@click.option("--out", type=str, default=None, help="Results directory [default: results/NAME].")
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE (TOML), e.g. duration=5.0")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON only.")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
@click.option("--jobs", type=int, default=None, help="Worker processes [default: 1].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@handle_errors
def run_command(
    file: str,
    out: str | None,
    overrides: tuple[str, ...],
    as_json: bool,
    no_figures: bool,
    jobs: int | None,
    dask: str | None,
) -> None:
    """Run the experiment FILE with each of its controllers and write a results directory."""
    from .experiments import Experiment, format_table, metrics_table, run_experiment, save_run

    setup = Experiment.load(file, overrides).build()
    experiment = setup.experiment
    with _executor(jobs, dask, default_jobs=1) as executor:
        run = run_experiment(setup, executor=executor)
    target = Path(out) if out else Path("results") / experiment.name
    save_run(run, target, figures=not no_figures)
    if as_json:
        payload = run.metrics_dict()
        payload["results_dir"] = str(target)
        click.echo(json.dumps(payload, indent=2))
        return
    click.echo(f"{experiment.config.title or experiment.name}")
    click.echo(format_table(metrics_table(run)))
    for name, controller_run in run.runs.items():
        if controller_run.result.diverged:
            click.echo(
                f"warning: {name} diverged at t = {controller_run.result.diverged_at:g} s "
                f"({controller_run.result.reason})",
                err=True,
            )
    click.echo(f"results: {target}")


# ---------------------------------------------------------------------------- reproduce


@main.command("reproduce")
@click.option("--out", type=str, default="results/paper", show_default=True)
@click.option(
    "--experiments", "experiments_dir", type=str, default=None, help="Folder of the four files."
)
@click.option("--jobs", type=int, default=None, help="Worker processes [default: 2].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--no-sensitivity", is_flag=True, help="Skip the sensitivity study.")
@handle_errors
def reproduce_command(
    out: str, experiments_dir: str | None, jobs: int | None, dask: str | None, no_sensitivity: bool
) -> None:
    """Reproduce the paper's Tables 4, 5, 6, 8, 9 and Figures 5-8 into OUT/report.md."""
    from .reproduction import reproduce

    bar: Any = None

    def start(total: int) -> None:
        nonlocal bar
        bar = click.progressbar(length=total, label="simulating", file=sys.stderr, show_eta=True)
        bar.__enter__()

    def advance(count: int) -> None:
        if bar is not None:
            bar.update(count)

    try:
        with _executor(jobs, dask, default_jobs=2) as executor:
            result = reproduce(
                out,
                experiments_dir=experiments_dir,
                executor=executor,
                sensitivity=not no_sensitivity,
                progress=advance,
                on_total=start,
            )
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    for line in result.summary_lines():
        click.echo(line)
    click.echo(f"report: {Path(out) / 'report.md'}")


@main.command("fit-steps")
@click.argument("file", type=str)
@click.option(
    "--aggregation",
    type=click.Choice(["sum", "mean", "norm", "all"]),
    default="sum",
    show_default=True,
)
@click.option("--json", "as_json", is_flag=True)
@handle_errors
def fit_steps_command(file: str, aggregation: str, as_json: bool) -> None:
    """Fit the step amplitudes of FILE to the PD+G row of the paper's Table 4."""
    _note_engine()
    from dataclasses import asdict

    from .experiments import Experiment
    from .reproduction import fit_step_amplitudes

    setup = Experiment.load(file).build()
    choices = ["sum", "mean", "norm"] if aggregation == "all" else [aggregation]
    fits = [fit_step_amplitudes(setup, aggregation=choice) for choice in choices]
    if as_json:
        click.echo(json.dumps([asdict(fit) for fit in fits], indent=2))
        return
    for fit in fits:
        amplitude = ", ".join(f"{a:.4f}" for a in fit.amplitude)
        relative = ", ".join(f"{k.upper()} {100 * v:+.2f} %" for k, v in fit.relative.items())
        click.echo(
            f"{fit.aggregation:>4}: amplitude = [{amplitude}] rad; {relative}; "
            f"RMS log-residual {fit.residual_rms:.4f} ({fit.evaluations} runs)"
        )


# ---------------------------------------------------------------------------- view


@main.command("view")
@click.argument("results_dir", type=str)
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--port", type=int, default=None, help="Web port [default: 7000, or the next free].")
@click.option("--speed", type=float, default=1.0, show_default=True, help="Playback speed.")
@click.option("--loop", is_flag=True, help="Play again and again until Ctrl-C.")
@click.option(
    "--layout", type=click.Choice(["side", "overlay"]), default="side", show_default=True
)
@click.option("--html", "html_file", type=str, default=None, help="Write a self-contained page.")
@click.option("--fps", type=float, default=25.0, show_default=True, help="Frames/s of --html.")
@click.option("--wait/--no-wait", default=True, show_default=True, help="Wait for a browser.")
@click.option(
    "--geometry",
    type=click.Choice(["auto", "visual", "collision"]),
    default="auto",
    show_default=True,
    help="Meshes to draw (auto: visual unless over 2 MB, then collision).",
)
@handle_errors
def view_command(
    results_dir: str,
    host: str,
    port: int | None,
    speed: float,
    loop: bool,
    layout: str,
    html_file: str | None,
    fps: float,
    wait: bool,
    geometry: str,
) -> None:
    """Play the runs of RESULTS_DIR in meshcat: live in a browser, or as a saved page."""
    from .viewer import Recording, Viewer, ViewerError

    if not (speed > 0 and fps > 0):
        raise ViewerError("expected positive --speed and --fps")
    recording = Recording.load(results_dir)
    viewer = Viewer(recording, host=host, port=port, layout=layout, geometry=geometry)
    with viewer:
        if html_file is not None:
            path = viewer.save_html(html_file, fps=fps)
            size = path.stat().st_size / 1e6
            click.echo(f"wrote {path} ({size:.1f} MB, {fps:g} frames/s); open it from disk")
            return
        if viewer.server.note:
            click.echo(viewer.server.note)
        click.echo(f"meshcat viewer: {viewer.url}", nl=True)
        sys.stdout.flush()
        try:
            if wait:
                click.echo("waiting for a browser to open the page (Ctrl-C to stop)...")
                viewer.wait_for_browser()
            viewer.play(speed=speed, loop=loop)
        except KeyboardInterrupt:
            click.echo("stopped")


if __name__ == "__main__":  # pragma: no cover
    main()
