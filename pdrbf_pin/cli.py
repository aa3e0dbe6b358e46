"""The ``pdrbf`` command. It parses, calls the library, prints, and maps outcomes to exit codes.

Only this module imports click and only this module prints or exits. Exit codes: 0 ok, 1 a
check failed (``verify``), 2 bad input, 3 a run diverged, 130 interrupted (Ctrl-C). Library
errors name parameters as the library does (``count``); :func:`_error_line` shows them as the
command's flags (``--count``).
"""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import click

from .errors import ConfigError, PdrbfError

F = TypeVar("F", bound=Callable[..., Any])

#: Exit status of a check that ran and failed (``verify``).
EXIT_CHECK_FAILED = 1
#: Exit status for bad input (files, fields, values), as for click's usage errors.
EXIT_BAD_INPUT = 2
#: Exit status when a run diverged (its results are written, its metrics are null).
EXIT_DIVERGED = 3
#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130

#: Library parameter names whose flag is not the command's option of the same name (the
#: rest map to the option whose Python name they are: ``count`` → ``--count``, ``fraction``
#: → ``--perturb`` in ``sweep montecarlo``).
PARAMETER_FLAGS = {"overrides": "--set", "random": "--random"}


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a command that can pick up where it stopped; ``hint`` says how."""

    def __init__(self, hint: str):
        super().__init__(hint)
        self.hint = hint


def _flag(parameter: str) -> str | None:
    """The current command's flag for the library parameter ``parameter``, if it has one."""
    if parameter in PARAMETER_FLAGS:
        return PARAMETER_FLAGS[parameter]
    context = click.get_current_context(silent=True)
    if context is None:
        return None
    for option in context.command.params:
        if isinstance(option, click.Option) and option.name == parameter:
            return max(option.opts, key=len)
    return None


def _error_line(exc: PdrbfError) -> str:
    """The one line shown for a toolkit error: its text, with the parameter as a flag."""
    field = exc.field
    if field and not field.startswith("-"):
        head, space, rest = field.partition(" ")
        flag = _flag(head)
        if flag is not None:
            field = f"{flag}{space}{rest}"
    where = ": ".join(part for part in (exc.source, field) if part)
    text = f"{where}: {exc.message}" if where else exc.message
    return " ".join(text.split())


def _fail(message: str) -> None:
    click.echo(f"pdrbf: error: {message}", err=True)
    sys.exit(EXIT_BAD_INPUT)


def handle_errors(function: F) -> F:
    """Turn the toolkit's errors into one line on stderr and exit 2, and a user's Ctrl-C into
    ``pdrbf: interrupted`` (with how to resume, where a command can) and exit 130."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ._interrupt import interrupts_outside_compilers

        try:
            with interrupts_outside_compilers():  # else numba's compiler may swallow Ctrl-C
                return function(*args, **kwargs)
        except PdrbfError as exc:
            _fail(_error_line(exc))
        except KeyboardInterrupt as exc:
            hint = exc.hint if isinstance(exc, Interrupted) else None
            click.echo("pdrbf: interrupted" + (f"; {hint}" if hint else ""), err=True)
            sys.exit(EXIT_INTERRUPTED)

    return wrapper  # type: ignore[return-value]


def _report_divergence(diverged: dict[str, str]) -> None:
    """One line on stderr per diverged controller, then exit 3 (when any diverged)."""
    for name, note in diverged.items():
        click.echo(f"pdrbf: {name} {note}; its metrics are null", err=True)
    if diverged:
        sys.exit(EXIT_DIVERGED)


@functools.cache
def _note_native() -> bool:
    """Say once, on stderr, when simulations run without the compiled plant step; whether
    they do run with it."""
    from .plant import NATIVE, native_status

    if not NATIVE:
        click.echo(f"pdrbf: note: plant step: {native_status()} (slower)", err=True)
    return NATIVE


def _note_engine(arms: Sequence[Any] = ()) -> None:
    """Say once, on stderr, when simulations run without the compiled plant step, and which
    dynamics the ``arms`` (ArmModels: the plants about to run) get: their generated kernels
    are loaded here, built on first use with a progress line, so that workers find them in
    the cache; the numeric Pinocchio path is said with its reason."""
    from .kernels import load

    if not _note_native():
        return
    reasons: dict[str, list[str]] = {}
    for arm in arms:
        found = load(arm.model, progress=lambda line: click.echo(f"pdrbf: {line}", err=True))
        if found.path == "numeric":
            names = reasons.setdefault(found.reason, [])
            if arm.name not in names:
                names.append(arm.name)
    for reason, names in reasons.items():
        click.echo(
            f"pdrbf: note: dynamics of {', '.join(names)}: numeric Pinocchio ({reason})",
            err=True,
        )


def _executor(
    jobs: int | None, dask: str | None, default_jobs: int, arms: Sequence[Any] = ()
) -> Any:
    """The executor of ``--jobs`` / ``--dask``: local processes (``default_jobs`` unless
    ``--jobs`` says; 1 runs in this process) or a Dask scheduler (``--jobs``: the workers of
    a ``local`` cluster, default all cores). ``arms``: as :func:`_note_engine`."""
    from .executors import make_executor

    _note_engine(arms)
    if dask is None:
        return make_executor(default_jobs if jobs is None else jobs)
    return make_executor(jobs, dask)


def _load_arm(urdf: str | None, robot: str | None) -> Any:
    from .model import ArmModel

    if urdf is None and robot is None:
        from .data import paper_urdf

        urdf = str(paper_urdf())
    if urdf is not None and robot is not None:
        raise click.UsageError("give --urdf or --robot, not both")
    return ArmModel.load(urdf=urdf, robot=robot)


def _force_option(function: F) -> F:
    """``--force``, on every command that writes."""
    return click.option(
        "--force",
        is_flag=True,
        help="Replace an output (file or folder) that pdrbf did not write.",
    )(function)


def _controllers_option(function: F) -> F:
    """``--controllers a,b``: run (or show) only these controllers of the file, in this order."""
    return click.option(
        "--controllers",
        "controllers",
        default=None,
        help="Comma-separated: only these controllers of the file, in this order.",
    )(function)


def _chosen(text: str | None) -> list[str] | None:
    """The names of a comma-separated option (``--controllers``, ``--params``; ``None``:
    the option was not given)."""
    if text is None:
        return None
    return [part.strip() for part in text.split(",") if part.strip()]


def _selected(experiment: Any, text: str | None) -> Any:
    """``experiment`` with only the controllers of ``--controllers`` (all without it)."""
    names = _chosen(text)
    return (
        experiment if names is None else experiment.with_controllers(names, field="--controllers")
    )


def _strict_option(function: F) -> F:
    """``--strict``, on every command that runs an experiment."""
    return click.option(
        "--strict",
        is_flag=True,
        help="Turn warnings into errors: exit 2 before anything is written.",
    )(function)


def _setup_checks(setup: Any) -> list[Any]:
    """The warnings of ``setup`` before it runs (:func:`~pdrbf_pin.run_warnings.setup_warnings`),
    and a ``pdrbf: note:`` line for each note of its reference (a Cartesian path's IK
    residual)."""
    from .run_warnings import setup_warnings

    for line in setup.reference.notes():
        click.echo(f"pdrbf: note: {line}", err=True)
    return setup_warnings(setup)


def _warn(warnings: list[Any], strict: bool, *, ran: bool) -> None:
    """One ``pdrbf: warning:`` line on stderr per warning; under ``--strict`` any warning is
    an error (exit 2) raised before anything is written (``ran``: the runs are done)."""
    for warning in warnings:
        click.echo(f"pdrbf: warning: {warning.line()}", err=True)
    if strict and warnings:
        done = "nothing was written" if ran else "nothing was run or written"
        count = len(warnings)
        raise ConfigError(
            f"{count} warning{'s' if count > 1 else ''} (above); {done}",
            field="--strict",
        )


def _check_out(path: str | Path, force: bool, *, flag: str = "--out", file: bool = False) -> Path:
    """Refuse, before anything runs, an output that would replace data pdrbf did not write
    or that cannot be written (the rules: :mod:`pdrbf_pin._io`)."""
    from ._io import OutputConflictError, OutputExistsError, check_output

    try:
        check_output(path, force=force, single_file=file)
    except OutputConflictError:
        raise  # --force does not help; its message says what does
    except OutputExistsError as exc:
        raise OutputExistsError(
            f"{exc.message}; choose another {flag}, or pass --force", source=exc.source
        ) from exc
    return Path(path)


class _NoProgress:
    def update(self, count: int) -> None:
        pass

    def __enter__(self) -> _NoProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


def _progress(length: int, label: str) -> Any:
    """A progress bar on stderr when it is a terminal; outside one (a log, a pipe) nothing."""
    if not sys.stderr.isatty():
        return _NoProgress()
    return click.progressbar(length=length, label=label, file=sys.stderr, show_eta=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="pdrbf-pin")
def main() -> None:
    """Adaptive PD+G and RBF-network control of robot manipulators, on Pinocchio.

    \b
    Exit codes:
      0    ok
      1    a check failed (verify)
      2    bad input (a file, key, value or option), one line on stderr
      3    a run diverged (run, tune's rerun, reproduce's tests); its metrics are null
      130  interrupted (Ctrl-C); sweep montecarlo and benchmark say how to --resume
    """


@main.command("robots")
@click.option("--json", "as_json", is_flag=True, help="Print JSON: name, dof, urdf, locked.")
@handle_errors
def robots_command(as_json: bool) -> None:
    """List every example-robot-data arm usable by name, with its DOF and source."""
    from .model import ROBOTS, ArmModel

    rows = []
    for entry in ROBOTS.values():
        arm = ArmModel.from_robot(entry.name)
        rows.append(
            {
                "name": entry.name,
                "dof": arm.n,
                "urdf": str(arm.source.urdf),
                "locked": list(arm.source.locked_joints),
                "description": entry.description,
            }
        )
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    for row in rows:
        click.echo(f"{row['name']:<28} {row['dof']} DOF  {row['description']}")
        click.echo(f"{'':<28} {row['urdf']}")


@main.command("kernels")
@click.argument("arms", nargs=-1)
@handle_errors
def kernels_command(arms: tuple[str, ...]) -> None:
    """Build the generated dynamics kernels ahead of their first use: the tracer (once per
    Pinocchio, CasADi and compiler release, minutes) and the kernels of each of ARMS (an
    example-robot-data name of `pdrbf robots` or a URDF path), into the cache
    (PDRBF_KERNEL_CACHE, else the user's cache folder).

    Exit 1 when kernels cannot be built here (no compiler, no CasADi): the numeric path
    serves. `make` runs it at install for the arms the test suite uses.
    """
    from .kernels import build, load
    from .model import ArmModel

    def say(line: str) -> None:
        click.echo(f"pdrbf: {line}", err=True)

    found = build.versions()
    build.failure_marker(found).unlink(missing_ok=True)  # an earlier failure: try again
    try:
        build.tracer(build.find_toolchain(), found, say)
    except build.BuildFailure as failure:
        say(f"no generated kernels here, the numeric path serves: {failure}")
        sys.exit(1)
    for name in arms:
        arm = ArmModel.from_urdf(name) if name.endswith(".urdf") else ArmModel.from_robot(name)
        kernels = load(arm.model, progress=say)
        if kernels.path != "generated":
            say(f"{name}: the numeric path serves: {kernels.reason}")
            sys.exit(1)
        click.echo(f"{name}: generated kernels in {build.cache_root()}")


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
    from .verification import check_skew_symmetry, counterexample_coriolis, skew_lines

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
        for line in skew_lines(arm, reports):
            click.echo(line)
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
@_force_option
@click.option("--jobs", type=int, default=None, help="Local processes [default: 2].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--json", "as_json", is_flag=True)
@_strict_option
@_controllers_option
@handle_errors
def sweep_delay(
    file: str,
    max_ms: float,
    step_ms: float | None,
    threshold: float,
    overrides: tuple[str, ...],
    out: str | None,
    force: bool,
    jobs: int | None,
    dask: str | None,
    as_json: bool,
    strict: bool,
    controllers: str | None,
) -> None:
    """For each controller of FILE, the largest sensor-to-actuator delay it tolerates."""
    from .experiments import Experiment
    from .sweeps import delay_sweep, save_delay_sweep

    setup = _selected(Experiment.load(file, overrides), controllers).build()
    target = _check_out(out or Path("results") / f"{setup.name}_delay", force)
    warnings = _setup_checks(setup)
    _warn(warnings, strict, ran=False)
    with _executor(jobs, dask, default_jobs=2, arms=[setup.plant]) as executor:
        sweep = delay_sweep(
            setup, max_ms=max_ms, step_ms=step_ms, threshold=threshold, executor=executor
        )
    figure = save_delay_sweep(sweep, target, force=force)
    if as_json:
        payload = {**sweep.to_dict(), "warnings": [warning.to_dict() for warning in warnings]}
        click.echo(json.dumps(payload, indent=2))
        return
    for name in sweep.itae:
        margin = sweep.margin_ms(name)
        first = sweep.first_divergence(name)
        if margin is None and first is not None and first[0] == 0.0:
            text = f"none (without delay it {first[1]})"
        else:
            text = "none (fails without delay)" if margin is None else f"{margin:g} ms"
        diverges = "" if first is None else f"; at {first[0]:g} ms it {first[1]}"
        predicted = sweep.predicted_ms.get(name)
        linear = "" if predicted is None else f"; predicted unstable from {predicted:g} ms"
        click.echo(
            f"{name}: tolerates delays up to {text} (ITAE ≤ {threshold:g}× its delay-free value)"
            f"{diverges}{linear}"
        )
    for name, why in sweep.skipped.items():
        click.echo(f"{name}: skipped ({why})")
    click.echo(f"figure: {figure}")


def _draw_options(function: F) -> F:
    """``--perturb-only`` and ``--vary``: what each drawn plant varies (sweep, tune)."""
    function = click.option(
        "--vary",
        multiple=True,
        metavar="KEY=LOW:HIGH",
        help="An event parameter drawn uniformly per plant (events.0.mass=1:3).",
    )(function)
    return click.option(
        "--perturb-only",
        "perturb_only",
        default=None,
        metavar="GLOB[,GLOB]",
        help="Perturb only these parameters (*.mass, link2.*, joint2.damping).",
    )(function)


def _ranges(items: tuple[str, ...]) -> list[Any]:
    """The ranges of ``--vary`` (each KEY=LOW:HIGH)."""
    from .events import EventRange

    return [EventRange.parse(item, field="--vary") for item in items]


@sweep_group.command("montecarlo")
@click.argument("file", type=str)
@click.option("--count", type=int, required=True, help="Plants to sample.")
@click.option(
    "--perturb",
    "fraction",
    type=float,
    required=True,
    help="±P relative, in (0, 1) (0: only --vary).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=str, default=None, help="Folder [default: results/NAME_mc].")
@click.option("--batch-size", type=int, default=64, show_default=True, help="Runs in lock-step.")
@click.option("--jobs", type=int, default=None, help="Local processes [default: all cores].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option(
    "--resume",
    is_flag=True,
    help="Keep OUT's samples (same settings; a larger --count extends), run the rest.",
)
@_force_option
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@_strict_option
@_controllers_option
@_draw_options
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
    force: bool,
    overrides: tuple[str, ...],
    strict: bool,
    controllers: str | None,
    perturb_only: str | None,
    vary: tuple[str, ...],
) -> None:
    """Every controller of FILE on COUNT plants with all parameters perturbed by ±P (or those
    of --perturb-only), and the event parameters of --vary drawn in their ranges."""
    from .executors import make_executor
    from .experiments import Experiment
    from .sweeps import check_montecarlo_target, montecarlo, montecarlo_markdown

    setup = _selected(Experiment.load(file, overrides), controllers).build()
    target = Path(out) if out else Path("results") / f"{setup.name}_mc"
    if not (resume and (target / "samples.csv").is_file()):
        _check_out(target, force)
    only, ranges = _chosen(perturb_only), _ranges(vary)
    if count >= 1:  # else montecarlo says what is wrong
        check_montecarlo_target(
            setup,
            count=count,
            fraction=fraction,
            seed=seed,
            out_dir=target,
            resume=resume,
            force=force,
            perturb_only=only,
            vary=ranges,
        )
    _warn(_setup_checks(setup), strict, ran=False)
    _note_engine([setup.plant])
    with make_executor(jobs, dask) as executor:
        click.echo(
            f"{count} plants × {len(setup.controller_names)} controllers on "
            f"{executor.description}",
            err=True,
        )
        try:
            with _progress(count, "plants") as bar:
                result = montecarlo(
                    setup,
                    count=count,
                    fraction=fraction,
                    seed=seed,
                    out_dir=target,
                    executor=executor,
                    batch_size=batch_size,
                    resume=resume,
                    force=force,
                    progress=bar.update,
                    perturb_only=only,
                    vary=ranges,
                )
        except KeyboardInterrupt:
            if not (target / "samples.csv").is_file():
                raise
            raise Interrupted(
                f"the finished samples are kept in {target / 'samples.csv'}; run the same "
                "command with --resume to run only the rest"
            ) from None
    click.echo(montecarlo_markdown(result.summary()))
    click.echo(f"results: {target} (samples.csv, summary.json, summary.md, improvement.png)")


@main.command("tune")
@click.argument("file", type=str)
@click.option("--params", required=True, help="Comma-separated: kp, kd, alpha.")
@click.option(
    "--objective",
    default="itae",
    show_default=True,
    help="itae, itae:1,ise:10, or torque-aware: itae,torque_excess:1e-3 (or effort:1e-6).",
)
@click.option("--controller", default=None, help="Controller to tune [default: the last].")
@click.option(
    "--budget", type=int, default=200, show_default=True, help="At most this many runs (>= 5)."
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--spread", type=float, default=5.0, show_default=True, help="Search ×/÷ this.")
@click.option(
    "--boxes",
    type=click.Choice(["relative", "closed-loop"]),
    default="relative",
    show_default=True,
    help="relative: ×/÷ --spread of the file's values; closed-loop: bandwidth, damping, "
    "integral rate per joint (the same box for every controller).",
)
@click.option("--robust", type=int, default=0, show_default=True, help="Mean over N plants.")
@click.option("--perturb", type=float, default=0.2, show_default=True, help="±P with --robust.")
@click.option("--jobs", type=int, default=None, help="Local processes [default: all cores].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--out", type=str, default=None, help="Folder [default: results/NAME_tuned].")
@_force_option
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@_strict_option
@_controllers_option
@_draw_options
@handle_errors
def tune_command(
    file: str,
    params: str,
    objective: str,
    controller: str | None,
    budget: int,
    seed: int,
    spread: float,
    boxes: str,
    robust: int,
    perturb: float,
    jobs: int | None,
    dask: str | None,
    out: str | None,
    force: bool,
    overrides: tuple[str, ...],
    strict: bool,
    controllers: str | None,
    perturb_only: str | None,
    vary: tuple[str, ...],
) -> None:
    """Tune gains of a controller of FILE by differential evolution; rerun with the best.

    At most --budget candidate runs: a population of min(6 × parameters, budget / 2) (at
    least 5), the file's own gains among them, for budget / population - 1 generations. With
    --robust N, each candidate is scored by its mean over N perturbed plants (one run each),
    drawn as sweep montecarlo draws them (--perturb, --perturb-only, --vary).
    A diverged candidate scores worse than any other; exit 3 when every candidate or the
    rerun with the tuned gains diverged.
    """
    from .executors import make_executor
    from .experiments import (
        Experiment,
        format_table,
        metrics_table,
        metrics_table_notes,
        run_experiment,
        save_run,
    )
    from .run_warnings import run_warnings, tuning_warnings
    from .tuning import plan, search_centre, search_space, tune

    setup = _selected(Experiment.load(file, overrides), controllers).build()
    name = controller or setup.controller_names[-1]
    names = _chosen(params) or []
    target = _check_out(out or Path("results") / f"{setup.name}_tuned", force)
    if name in setup.config.controllers and spread > 1.0:  # else tune says what is wrong
        centre = search_centre(setup, name, names)
        space = search_space(setup, name, names, boxes=boxes, spread=spread)
        population, generations = plan(budget, space.dims)
        budget_warnings = tuning_warnings(
            name,
            budget,
            centre,
            spread,
            population,
            generations,
            searched=(space.dims, space.lines()),
        )
        _warn(_setup_checks(setup) + budget_warnings, strict, ran=False)
    bar = _progress(max(budget, 1), "runs")
    _note_engine([setup.plant])
    with make_executor(jobs, dask) as executor, bar:
        result = tune(
            setup,
            controller=name,
            params=names,
            objective=objective,
            budget=budget,
            seed=seed,
            spread=spread,
            boxes=boxes,
            robust=robust,
            perturb=perturb,
            executor=executor,
            progress=bar.update,
            perturb_only=_chosen(perturb_only),
            vary=_ranges(vary),
        )
    tuned = setup.with_overrides(result.overrides())
    run = run_experiment(tuned)
    _warn(run_warnings(run), strict, ran=True)
    tuning = json.dumps(result.to_dict(), indent=2) + "\n"
    save_run(run, target, force=force, command="tune", extra={"tuning.json": tuning})

    def shown(score: float) -> str:
        return "diverged" if math.isinf(score) else f"{score:.5g}"

    scores = f"{shown(result.initial_score)} -> {shown(result.best_score)}"
    diverged = f", {result.diverged} diverged" if result.diverged else ""
    click.echo(f"{name}: objective {objective} {scores} ({result.evaluations} runs{diverged})")
    box = search_space(setup, name, names, boxes=boxes, spread=spread)
    click.echo(f"  search box ({boxes}): " + "; ".join(box.lines()))
    if result.all_diverged:
        click.echo("  every candidate diverged: the gains are left as they were")
    for key in result.best:
        before = ", ".join(f"{v:.5g}" for v in result.initial[key])
        after = ", ".join(f"{v:.5g}" for v in result.best[key])
        click.echo(f"  {key}: [{before}] -> [{after}]")
    click.echo("best objective per generation: " + ", ".join(shown(v) for v in result.history))
    table = metrics_table(run)
    click.echo(format_table(table))
    for line in metrics_table_notes(table):
        click.echo(line)
    click.echo(f"results: {target} (tuning.json, the rerun with the tuned gains)")
    if result.all_diverged:
        click.echo(
            f"pdrbf: every one of the {result.evaluations} candidates of {name} diverged",
            err=True,
        )
        sys.exit(EXIT_DIVERGED)
    _report_divergence(run.diverged)


# ---------------------------------------------------------------------------- benchmark


@main.command("benchmark")
@click.argument("files", nargs=-1, required=True, type=str)
@_controllers_option
@click.option("--reference", default=None, help="Controller compared against [default: first].")
@click.option("--plants", type=int, default=30, show_default=True, help="Held-out plants.")
@click.option("--perturb", type=float, default=0.2, show_default=True, help="±P relative.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--tune/--no-tune",
    "tune",
    default=True,
    show_default=True,
    help="Tune every controller first (--no-tune: the files' gains as they are).",
)
@click.option("--generations", type=int, default=10, show_default=True, help="Per search (>= 10).")
@click.option(
    "--tuning-seeds", type=int, default=3, show_default=True, help="Searches per controller."
)
@click.option(
    "--tuning-plants", type=int, default=5, show_default=True, help="Plants of the objective."
)
@click.option(
    "--boxes",
    type=click.Choice(["closed-loop", "relative"]),
    default="closed-loop",
    show_default=True,
    help="closed-loop: one box of bandwidth, damping, integral rate for every controller; "
    "relative: ×/÷ --spread of each file's values.",
)
@click.option(
    "--spread", type=float, default=5.0, show_default=True, help="Relative entries ×/÷ this."
)
@click.option(
    "--objective",
    default="itae,torque_excess:1e-3,speed_excess:1,range_excess:10",
    show_default=True,
    help="The tuning objective (tune's syntax).",
)
@click.option(
    "--params", default=None, help="Tuned parameters [default: all each controller has]."
)
@click.option("--index", default="itae", show_default=True, help="The index compared.")
@click.option(
    "--out",
    type=str,
    default=None,
    help="Folder [default: results/benchmark, or results/STUDY for a study file].",
)
@click.option("--jobs", type=int, default=None, help="Local processes [default: all cores].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option(
    "--resume",
    is_flag=True,
    help="Reuse OUT's finished tuning searches and evaluations (same protocol), run the rest.",
)
@_force_option
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to every FILE.")
@_strict_option
@_draw_options
@handle_errors
def benchmark_command(
    files: tuple[str, ...],
    controllers: str | None,
    reference: str | None,
    plants: int,
    perturb: float,
    seed: int,
    tune: bool,
    generations: int,
    tuning_seeds: int,
    tuning_plants: int,
    boxes: str,
    spread: float,
    objective: str,
    params: str | None,
    index: str,
    out: str | None,
    jobs: int | None,
    dask: str | None,
    resume: bool,
    force: bool,
    overrides: tuple[str, ...],
    strict: bool,
    perturb_only: str | None,
    vary: tuple[str, ...],
) -> None:
    """Is controller A better than B, and how sure are we? Tune every controller of the
    FILEs (the tests) under one protocol, run all on the same held-out --plants, and write
    per test × controller the median index with its 95 % bootstrap interval, the paired
    ratio and win rate against --reference with theirs, and Holm-corrected Wilcoxon
    p-values (the protocol: the results' README and benchmark.json).

    FILE may instead be one study file: a [benchmark] table stating the tests (experiment
    files relative to it), the controllers, the reference, --set overrides and the protocol
    (the options' names, docs/experiment-files.md). An option given here replaces the
    file's value (--set and --vary add to its set and vary); the results say which came
    from where.

    Each finished tuning search and evaluation batch is kept in OUT/checkpoints as it
    completes: after an interruption, the same command with --resume runs only the rest,
    with the same results.
    """
    from click.core import ParameterSource

    from .benchmark import (
        BENCHMARK_FILES,
        CHECKPOINTS,
        benchmark_markdown,
        benchmark_record,
        check_benchmark,
        check_benchmark_target,
        planned_runs,
        run_benchmark,
    )
    from .executors import make_executor
    from .study import comparison
    from .tuning import parse_objective

    context = click.get_current_context()
    defaults = (ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP)
    given = {
        "set" if name == "overrides" else name
        for name in context.params
        if context.get_parameter_source(name) not in defaults
    }
    options = {
        "controllers": _chosen(controllers),
        "reference": reference,
        "plants": plants,
        "perturb": perturb,
        "seed": seed,
        "tune": tune,
        "generations": generations,
        "tuning_seeds": tuning_seeds,
        "tuning_plants": tuning_plants,
        "boxes": boxes,
        "spread": spread,
        "objective": objective,
        "params": _chosen(params),
        "index": index,
        "perturb_only": _chosen(perturb_only),
        "vary": _ranges(vary),
        "set": list(overrides),
    }
    plan = comparison(files, options, given)
    study = plan.study
    target = Path(out) if out else Path("results") / (study.source.stem if study else "benchmark")
    protocol = plan.protocol
    try:
        setups = plan.setups()
        if not (resume and (target / CHECKPOINTS).is_dir()):
            _check_out(target, force)
        check_benchmark(setups, protocol, plan.reference)  # refused before anything runs
        if protocol.tune:
            parse_objective(protocol.objective)
    except ConfigError as exc:
        raise plan.blamed(exc) from exc
    check_benchmark_target(target, benchmark_record(setups, protocol), resume=resume, force=force)
    _warn([w for setup in setups for w in _setup_checks(setup)], strict, ran=False)
    _note_engine([setup.plant for setup in setups])
    with make_executor(jobs, dask) as executor:
        click.echo(f"benchmark on {executor.description}", err=True)
        try:
            with _progress(planned_runs(setups, protocol), "runs") as bar:
                result = run_benchmark(
                    setups,
                    protocol=protocol,
                    out_dir=target,
                    reference=plan.reference,
                    executor=executor,
                    progress=bar.update,
                    resume=resume,
                    force=force,
                    origin=plan.origin,
                )
        except KeyboardInterrupt:
            if not (target / CHECKPOINTS).is_dir():
                raise
            raise Interrupted(
                f"the finished tuning searches and evaluations are kept in "
                f"{target / CHECKPOINTS}; run the same command with --resume to run only the "
                "rest"
            ) from None
    click.echo(benchmark_markdown(result))
    click.echo(f"results: {target} ({', '.join(BENCHMARK_FILES)})")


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
        except ValueError as exc:
            raise PerturbationError(
                f"expected a number, got {text!r}", field=f"{option} {key}", value=text
            ) from exc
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
@_force_option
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
    force: bool,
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
        target = _check_out(out or loaded.output, force, file=True)
        values = perturb_urdf(
            source or loaded.source, target, merged, note=loaded.note, force=force
        )
        click.echo(f"wrote {target} ({len(values)} parameters changed)")
        return
    if source is None:
        raise click.UsageError("give SOURCE (or --spec)")
    if out is None:
        raise click.UsageError("give --out")
    if fraction is not None:
        if sets or scales:
            raise click.UsageError("--random does not combine with --set/--scale")
        _check_out(out, force)
        rows = perturb_random(
            source,
            out,
            RandomPerturbation(fraction, include_lengths=lengths),
            count=count,
            seed=seed,
            force=force,
        )
        click.echo(f"wrote {len(rows)} URDFs and manifest.csv/json to {out}")
        return
    perturbation = Perturbation.from_tables(
        _assignments(sets, "--set"), _assignments(scales, "--scale")
    )
    _check_out(out, force, file=True)
    values = perturb_urdf(source, out, perturbation, force=force)
    for key, value in values.items():
        click.echo(f"  {key} = {value:g}")
    click.echo(f"wrote {out}")


# ---------------------------------------------------------------------------- analyze


@main.command("analyze")
@click.argument("file", type=str)
@click.option(
    "--max-delay",
    type=int,
    default=100,
    show_default=True,
    help="Cap of the delay-margin search [control samples].",
)
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE applied to FILE.")
@click.option("--json", "as_json", is_flag=True)
@_controllers_option
@handle_errors
def analyze(
    file: str,
    max_delay: int,
    overrides: tuple[str, ...],
    as_json: bool,
    controllers: str | None,
) -> None:
    """Each controller's discrete closed loop linearised at the final target (with FILE's
    delay): eigenvalues, predicted delay margin, noise-to-torque gain."""
    from .analysis import analyse
    from .experiments import Experiment

    setup = _selected(Experiment.load(file, overrides), controllers).build()
    result = analyse(setup, max_delay=max_delay)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2))
        return
    for name, item in result.controllers.items():
        _echo_analysis(name, item)
    for name, why in result.skipped.items():
        click.echo(f"{name}: skipped ({why})")


def _echo_analysis(name: str, item: Any) -> None:
    """One controller's table of ``pdrbf analyze``."""
    lin, period_ms = item.linearisation, item.period * 1e3

    def vector(values: Any) -> str:
        return "[" + ", ".join(f"{value:.4g}" for value in values) + "]"

    def mode(row: dict[str, Any] | None) -> str:
        if row is None:
            return "none"
        return f"|λ| {row['modulus']:.6f}, {_seconds(row['time_constant_s'])}, " + (
            f"{row['frequency_hz']:.3g} Hz"
        )

    click.echo(
        f"{name} ({item.kind}): at q* = {vector(lin.q)} rad, τ* = {vector(lin.torque)} N·m; "
        f"T_c = {period_ms:g} ms, delay {item.delay} samples"
    )
    marginal = sum(row["marginal"] for row in item.modes())
    click.echo(
        f"  {item.eigenvalues.shape[0]} states ({lin.neutral} neutral memory directions left "
        f"out); spectral radius {item.spectral_radius:.6f}; {marginal} marginal"
    )
    slowest, fastest = item.slowest_fastest()
    click.echo(f"  slowest mode: {mode(slowest)}; fastest: {mode(fastest)}")
    click.echo("   |λ|        time constant   frequency   eigenvalue")
    for row in item.modes():
        flag = "  marginal" if row["marginal"] else ""
        click.echo(
            f"   {row['modulus']:.6f}   {_seconds(row['time_constant_s']):>13}   "
            f"{row['frequency_hz']:7.3g} Hz   {row['real']:+.6f}{row['imag']:+.6f}j{flag}"
        )
    if item.unstable_delay is None:
        text = (
            f"stable up to the cap, {item.max_delay} samples ({item.max_delay * period_ms:g} ms)"
        )
    elif item.margin is None:
        text = "unstable without delay"
    else:
        text = (
            f"unstable from {item.unstable_delay} samples ({item.unstable_delay * period_ms:g} "
            f"ms): stable up to {item.margin} ({item.margin * period_ms:g} ms)"
        )
    click.echo(f"  predicted delay margin: {text}")
    gains = ", ".join(
        f"τ{j + 1} {total:.4g} (" + ", ".join(f"q{i + 1} {g:.3g}" for i, g in enumerate(row)) + ")"
        for j, (total, row) in enumerate(zip(item.total_noise_gain, item.noise_gain, strict=True))
    )
    click.echo(f"  noise → torque [N·m/rad RMS per rad RMS of position noise]: {gains}")
    for note in item.notes:
        click.echo(f"  note: {note}")


def _seconds(value: float) -> str:
    """A time constant [s] for the table (inf: marginal or growing)."""
    if not math.isfinite(value):
        return "inf"
    return f"{value * 1e3:.4g} ms" if value < 1.0 else f"{value:.4g} s"


# ---------------------------------------------------------------------------- run


@main.command("run")
@click.argument("file", type=str)
@click.option("--out", type=str, default=None, help="Results directory [default: results/NAME].")
@click.option("--set", "overrides", multiple=True, help="KEY=VALUE (TOML), e.g. duration=5.0")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON only.")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
@_force_option
@click.option("--jobs", type=int, default=None, help="Worker processes [default: 1].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option(
    "--roundoff",
    type=click.IntRange(min=0),
    default=0,
    help="Also run each controller as a round-off ensemble of N runs (q(0) offset by up to "
    "--roundoff-offset) and say whether it is reproducible to round-off or sensitive to it "
    "(then: median and 5-95 % quantiles, a finite-time Lyapunov exponent); with sensor noise, "
    "also a noise ensemble of N sensor seeds [default: 0, off; 30 is a good size].",
)
@click.option(
    "--roundoff-offset",
    type=click.FloatRange(min=0.0, min_open=True),
    default=1e-12,
    show_default=True,
    help="Largest offset of q(0) in a round-off ensemble [rad]; 1e-12 reveals only a strong "
    "sensitivity (a Lyapunov exponent above about 23 / duration), a larger one a weaker.",
)
@_strict_option
@_controllers_option
@handle_errors
def run_command(
    file: str,
    out: str | None,
    overrides: tuple[str, ...],
    as_json: bool,
    no_figures: bool,
    force: bool,
    jobs: int | None,
    dask: str | None,
    roundoff: int,
    roundoff_offset: float,
    strict: bool,
    controllers: str | None,
) -> None:
    """Run the experiment FILE with each of its controllers and write a results directory.

    Exit 3 when a controller's run diverged (one line on stderr each; its metrics are null).
    A warning (limits exceeded, the start outside the joint range, URDF friction not
    simulated, a step after the end) is one line on stderr; --strict makes it exit 2.
    """
    from .controllers.custom import imports
    from .experiments import (
        Experiment,
        format_table,
        metrics_table,
        metrics_table_notes,
        run_experiment,
        sample_count,
        save_run,
    )
    from .roundoff import (
        RoundoffEnsemble,
        ensemble_summary,
        ensemble_tasks,
        run_ensemble_task,
        verdict,
    )
    from .run_warnings import run_warnings

    loaded = _selected(Experiment.load(file, overrides), controllers)
    for line in imports(loaded.config.controllers):  # a user's class: its code runs
        click.echo(f"pdrbf: note: {line}", err=True)
    setup = loaded.build()
    experiment = setup.experiment
    target = _check_out(out or Path("results") / experiment.name, force)
    if roundoff == 1:
        raise ConfigError(
            "a round-off ensemble needs at least 2 runs (0: off), got 1", field="roundoff"
        )
    warnings = _setup_checks(setup)
    _warn(warnings, strict, ran=False)
    tasks = (
        ensemble_tasks(setup, members=roundoff, offset=roundoff_offset)
        + ensemble_tasks(setup, members=roundoff, kind="noise")
        if roundoff
        else []
    )
    # Control samples, as they are simulated here (a run on a worker: when it ends); a bar
    # only on a terminal.
    runs = len(setup.controller_names) + roundoff * len(tasks)
    bar = _progress(sample_count(setup, runs), "simulating")
    with _executor(jobs, dask, default_jobs=1, arms=[setup.plant]) as executor, bar:
        run = run_experiment(setup, executor=executor, samples=bar.update)
        ensembles = {}
        for position, ensemble in executor.map_unordered(run_ensemble_task, tasks):
            ensembles[position] = ensemble
            bar.update(sample_count(setup, roundoff))
        ensembles = dict(sorted(ensembles.items()))
    after = run_warnings(run)
    _warn(after, strict, ran=True)
    warnings += after
    save_run(run, target, figures=not no_figures, force=force)
    by_kind: dict[str, dict[str, RoundoffEnsemble]] = {}
    for ensemble in ensembles.values():
        by_kind.setdefault(ensemble.kind, {})[ensemble.controller] = ensemble
    if as_json:
        payload = run.metrics_dict()
        payload["results_dir"] = str(target)
        payload["warnings"] = [warning.to_dict() for warning in warnings]
        for kind, key in (("round-off", "roundoff"), ("noise", "noise")):
            if kind in by_kind:
                payload[key] = {name: ensemble_summary(e) for name, e in by_kind[kind].items()}
        click.echo(json.dumps(payload, indent=2))
    else:
        click.echo(f"{experiment.config.title or experiment.name}")
        table = metrics_table(run)
        click.echo(format_table(table))
        for line in metrics_table_notes(table):
            click.echo(line)
        for kind, by_name in by_kind.items():
            click.echo(f"{kind} ensemble ({next(iter(by_name.values())).who}):")
            for name, ensemble in by_name.items():
                click.echo(f"  {name}: {verdict(ensemble)}")
        click.echo(f"results: {target}")
    _report_divergence(run.diverged)


# ---------------------------------------------------------------------------- reproduce


@main.command("reproduce")
@click.option("--out", type=str, default="results/paper", show_default=True)
@click.option(
    "--experiments", "experiments_dir", type=str, default=None, help="Folder of the four files."
)
@click.option("--jobs", type=int, default=None, help="Worker processes [default: 2].")
@click.option("--dask", type=str, default=None, help="Scheduler address, or 'local'.")
@click.option("--no-sensitivity", is_flag=True, help="Skip the sensitivity study.")
@click.option(
    "--roundoff",
    type=click.IntRange(min=0),
    default=30,  # roundoff.DEFAULT_MEMBERS (not imported here: the CLI starts fast)
    show_default=True,
    help="Runs per round-off ensemble (q(0) offset by up to 1e-12 rad), reported as median "
    "and 5-95 % quantiles where a run is sensitive to round-off; 0 skips them.",
)
@_force_option
@handle_errors
def reproduce_command(
    out: str,
    experiments_dir: str | None,
    jobs: int | None,
    dask: str | None,
    no_sensitivity: bool,
    roundoff: int,
    force: bool,
) -> None:
    """Reproduce the paper's Tables 4, 5, 6, 8, 9 and Figures 5-8 into OUT/report.md.

    Exit 3 when a run of the four tests diverged (sensitivity variants may diverge).
    """
    from ._io import results_directory
    from .reproduction import reproduce

    target = _check_out(out, force)
    bar: Any = None

    def start(total: int) -> None:
        nonlocal bar
        bar = _progress(total, "simulating")
        bar.__enter__()

    def advance(count: int) -> None:
        if bar is not None:
            bar.update(count)

    def more(count: int) -> None:
        if bar is not None and getattr(bar, "length", None) is not None:
            bar.length += count

    # Built beside OUT and put in place when complete: an interrupted run leaves OUT as it was.
    with results_directory(target, "reproduce", force=force) as staging:
        try:
            with _executor(jobs, dask, default_jobs=2, arms=[_load_arm(None, None)]) as executor:
                result = reproduce(
                    staging.resolve(),
                    experiments_dir=experiments_dir,
                    executor=executor,
                    sensitivity=not no_sensitivity,
                    roundoff=roundoff,
                    progress=advance,
                    on_total=start,
                    on_more=more,
                )
        finally:
            if bar is not None:
                bar.__exit__(None, None, None)
        _retarget(staging, target, ("report.md", "report.html", "reproduction.json"))
    for line in result.summary_lines():
        click.echo(line)
    click.echo(f"report: {Path(out) / 'report.md'} (one-file HTML: {Path(out) / 'report.html'})")
    _report_divergence(
        {
            f"{test}: {name}": note
            for test, run in result.runs.items()
            for name, note in run.diverged.items()
        }
    )


def _retarget(staging: Path, target: Path, names: tuple[str, ...]) -> None:
    """Make the files ``names`` of a folder built at ``staging`` name ``target`` instead (the
    sensitivity study's URDFs are written under it, and named by path in the report)."""
    from ._io import atomic_write_text

    old, new = str(staging.resolve()), str(target.resolve())
    for name in names:
        path = staging / name
        if path.is_file():
            text = path.read_text(encoding="utf-8")
            if old in text:
                atomic_write_text(path, text.replace(old, new))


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
    """Fit the step amplitudes of FILE to the PD+G row of the paper's Table 4.

    Prints, per aggregation, the residual at FILE's own amplitudes (the numbers `pdrbf
    reproduce` prints for it) and at the fitted ones, rounded as a file would hold them.
    """
    _note_engine()
    from dataclasses import asdict

    from .experiments import Experiment, step_amplitudes
    from .reproduction import (
        AMPLITUDE_DECIMALS,
        fit_step_amplitudes,
        fit_summary,
        step_residual,
    )

    setup = Experiment.load(file).build()
    choices = ["sum", "mean", "norm"] if aggregation == "all" else [aggregation]
    fits = [fit_step_amplitudes(setup, aggregation=choice) for choice in choices]
    # The same computation as the report's step-amplitude section, at the file's amplitudes.
    own = {choice: step_residual(setup, aggregation=choice) for choice in choices}
    if as_json:
        payload = [{**asdict(fit), "file_residual": own[fit.aggregation]} for fit in fits]
        click.echo(json.dumps(payload, indent=2))
        return
    digits = AMPLITUDE_DECIMALS
    amplitudes = step_amplitudes(setup.config)
    current = ", ".join(f"{a:.{digits}f}" for a in amplitudes)
    for fit in fits:
        amplitude = ", ".join(f"{a:.{digits}f}" for a in fit.amplitude)
        summary = fit_summary({**fit.relative, "rms_log": fit.residual_rms})
        click.echo(
            f"{fit.aggregation:>4}: file amplitude = [{current}] rad; "
            f"{fit_summary(own[fit.aggregation])}"
        )
        click.echo(
            f"{'':>4}  fitted amplitude = [{amplitude}] rad; {summary} ({fit.evaluations} runs)"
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
@click.option(
    "--package-dir",
    "package_dirs",
    multiple=True,
    help="A folder that resolves the URDF's package:// meshes (repeatable).",
)
@_force_option
@_controllers_option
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
    force: bool,
    controllers: str | None,
    package_dirs: tuple[str, ...],
) -> None:
    """Play the runs of RESULTS_DIR in meshcat: live in a browser, or as a saved page.

    The page names each arm's controller in its colour, shows the simulated time, and has
    play/pause, speed and time-slider controls (on the live page they take over from this
    command's playback until its "live" button is pressed).
    """
    from .viewer import Recording, Viewer, ViewerError

    if not (speed > 0 and fps > 0):
        raise ViewerError("expected positive --speed and --fps")
    recording = Recording.load(results_dir)
    names = _chosen(controllers)
    if names is not None:
        recording = recording.only(names)
    if html_file is not None:
        _check_out(html_file, force, flag="--html", file=True)
    viewer = Viewer(
        recording,
        host=host,
        port=port,
        layout=layout,
        geometry=geometry,
        package_dirs=package_dirs,
    )
    with viewer:
        if html_file is not None:
            path = viewer.save_html(html_file, fps=fps, force=force)
            size = path.stat().st_size / 1e6
            click.echo(f"wrote {path} ({size:.1f} MB, {fps:g} frames/s); open it from disk")
            return
        if viewer.server.note:
            click.echo(viewer.server.note)
        try:  # from the moment the address is out, Ctrl-C is the way to stop
            click.echo(f"meshcat viewer: {viewer.url}", nl=True)
            sys.stdout.flush()
            if wait:
                click.echo("waiting for a browser to open the page (Ctrl-C to stop)...")
                viewer.wait_for_browser()
            viewer.play(speed=speed, loop=loop)
        except KeyboardInterrupt:
            click.echo("stopped")


# ---------------------------------------------------------------------------- results, schema


@main.command("compare")
@click.argument("results_dirs", nargs=-1, required=True, type=str)
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON only.")
@click.option("--out", type=str, default=None, help="Write compare.md/.json/.png to this folder.")
@_force_option
@handle_errors
def compare_command(
    results_dirs: tuple[str, ...], as_json: bool, out: str | None, force: bool
) -> None:
    """The aggregate indices of RESULTS_DIRS (of `pdrbf run`) side by side.

    Relative differences are to the first directory, 100·(X − first)/first [%]; a diverged
    run shows as "diverged at t = … s".
    """
    from .compare import compare_results, save_comparison

    target = None if out is None else _check_out(out, force)
    comparison = compare_results(results_dirs)
    if target is not None:
        save_comparison(comparison, target, force=force)
    if as_json:
        click.echo(json.dumps(comparison.to_dict(), indent=2))
        return
    click.echo(comparison.text())
    if target is not None:
        click.echo(f"results: {target} (compare.md, compare.json, compare.png)")


@main.command("plot")
@click.argument("results_dir", type=str)
@click.option("--out", type=str, default=None, help="Folder [default: RESULTS_DIR/figures].")
@click.option(
    "--format", "fmt", type=click.Choice(["png", "svg", "pdf"]), default="png", show_default=True
)
@_force_option
@handle_errors
def plot_command(results_dir: str, out: str | None, fmt: str, force: bool) -> None:
    """Redraw the figures of RESULTS_DIR from its saved trajectories."""
    from .compare import plot_results

    target = None if out is None else _check_out(out, force)
    paths = plot_results(results_dir, target, fmt=fmt, force=force)
    for path in paths:
        click.echo(f"wrote {path}")


@main.command("schema")
@click.option("--markdown", is_flag=True, help="The reference (docs/experiment-files.md).")
@click.option("--out", type=str, default=None, help="Write to this file instead of stdout.")
@_force_option
@handle_errors
def schema_command(markdown: bool, out: str | None, force: bool) -> None:
    """Print the JSON Schema of experiment files (or, with --markdown, their reference).

    \b
    Editors validate TOML against it: pdrbf schema > experiment.schema.json, then a first
    line `#:schema ./experiment.schema.json` in the experiment file (Taplo, Even Better TOML).
    """
    from .schema_docs import experiment_files_markdown, schema_json

    text = experiment_files_markdown() if markdown else schema_json()
    if out is None:
        click.echo(text, nl=False)
        return
    from ._io import write_file

    _check_out(out, force, file=True)  # both outputs carry the generated-file signature
    write_file(out, text, force=force, checked=False)
    click.echo(f"wrote {out}")


if __name__ == "__main__":  # pragma: no cover
    main()
