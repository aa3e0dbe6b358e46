"""Benchmark study files: the whole comparison of ``pdrbf benchmark`` in one TOML file.

A study file holds one top-level ``[benchmark]`` table, which is how it is told from an
experiment file (an experiment has no such key: it would be an unknown one)::

    [benchmark]
    tests = [
        "../paper/step.toml",                                   # relative to this file
        # the same file again, under its own overrides (and a name of its own)
        { file = "../paper/step.toml", set = ["name=step_delay", "delay_samples=2"] },
    ]
    controllers = ["pdg", "pidg_2dof", "pdg_rbfnn"]             # in this order
    reference = "pdg"
    set = ["controllers.pidg_2dof.kp=[49.8072, 18.4379]"]      # applied to every test
    plants = 30
    perturb = 0.2
    seed = 1

Its keys are the command's options (``--tuning-seeds`` is ``tuning_seeds``), and those of
the :class:`~pdrbf_pin.benchmark.Protocol` have its defaults (one copy: the model takes them
from the dataclass). It is validated as experiment files are (:mod:`pdrbf_pin.experiments.
_messages`: one line naming the file and key, the closest valid key for a typo).

:func:`comparison` joins a study (or none) and the command's options into one
:class:`Comparison`: an option given on the command line replaces the file's value, except
``--set``, applied after the file's ``set`` (and after a test's own ``set``: the command
line wins over a test's set, which wins over the study's), and ``--vary``, which adds to the
file's ``vary`` (the same key: replaced). Each setting records where it came from
(:attr:`Comparison.origin`, kept in the results' ``benchmark.json`` and README), and an
error about a setting the file gave names the file and its key (``paper_arm.toml:
benchmark.plants: expected at least 6 evaluation plants, got 3``).
"""

from __future__ import annotations

import re
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import ValidationError, field_validator

from ._io import file_sha256
from .benchmark import FROM_DEFAULT, FROM_OPTION, FROM_STUDY, Protocol
from .errors import ConfigError, MissingFileError
from .events import EventRange
from .experiments import Experiment, Setup, read_toml
from .experiments._messages import explain
from .experiments.config import MonteCarloConfig, PerturbOnly, VaryRanges, _Strict
from .field_meta import DIMENSIONLESS, about
from .simulation import field_defaults
from .tuning import BOXES, INDICES

#: The top-level table that makes a TOML file a study file.
STUDY_TABLE = "benchmark"
#: The protocol's defaults (the study's, the command's).
PROTOCOL = field_defaults(Protocol)

if TYPE_CHECKING:
    BoxesName = str
    IndexName = str
else:  # the choices of pdrbf_pin.tuning, generated
    BoxesName = Literal[BOXES]
    IndexName = Literal[INDICES]


class StudyTest(_Strict):
    """A test of a study under overrides of its own: ``{ file = "../realism/step.toml",
    set = ["name=realism_delay", "delay_samples=2"] }`` (a 2 ms delay)."""

    file: Annotated[str, about("the experiment file, relative to the study file")]
    set: Annotated[
        list[str] | None,
        about(
            "`KEY=VALUE` overrides of this test only, applied after the study's `set` and "
            "before `--set`"
        ),
    ] = None


class BenchmarkTable(_Strict):
    """``[benchmark]``: what a study compares and under which protocol; every key but
    ``tests`` is optional, and a command-line option replaces it. ``perturb_only`` and
    ``vary`` choose what each drawn plant varies, as in ``[montecarlo]``."""

    tests: Annotated[
        list[str | StudyTest],
        about(
            "the experiment files compared (the tests), relative to this file; each has the "
            "same controllers, or `controllers` chooses them. An item may be a table `{ file "
            '= "FILE", set = ["KEY=VALUE", ...] }`: that test\'s own overrides, applied after '
            "the study's `set` and before `--set`; the tests are told apart by their "
            "experiment's `name` (the same file twice: a `name=` in each set)"
        ),
    ]
    controllers: Annotated[
        list[str] | None,
        about("only these controllers of the tests, in this order (default: the first test's)"),
    ] = None
    reference: Annotated[
        str | None,
        about("the controller the others are compared with (default: the first)"),
    ] = None
    set: Annotated[
        list[str] | None,
        about(
            "`KEY=VALUE` overrides applied to every test, as `--set` (a key of a new "
            "`controllers.NAME` adds that controller)"
        ),
    ] = None
    plants: Annotated[
        int, about("held-out evaluation plants per test (at least 6)", unit="plants")
    ] = PROTOCOL["plants"]
    perturb: Annotated[
        float,
        about("±fraction of each drawn parameter, in (0, 1)", unit=DIMENSIONLESS),
    ] = PROTOCOL["perturb"]
    seed: Annotated[
        int,
        about(
            "root seed: its children draw the tuning plants, the evaluation plants, the "
            "searches' seeds and the bootstrap resamples",
            unit=DIMENSIONLESS,
        ),
    ] = PROTOCOL["seed"]
    tune: Annotated[
        bool, about("tune every controller first (false: the files' gains as they are)")
    ] = PROTOCOL["tune"]
    generations: Annotated[
        int,
        about(
            "generations of differential evolution per search, for every controller (at "
            "least 10): (1 + G)·6·d runs for d tuned entries",
            unit="generations",
        ),
    ] = PROTOCOL["generations"]
    tuning_seeds: Annotated[
        int,
        about(
            "independent searches per controller, the best kept (at least 3; their spread "
            "says whether the search converged)",
            unit="searches",
        ),
    ] = PROTOCOL["tuning_seeds"]
    tuning_plants: Annotated[
        int,
        about(
            "plants of the robust objective, drawn apart from the evaluation plants", unit="plants"
        ),
    ] = PROTOCOL["tuning_plants"]
    boxes: Annotated[
        BoxesName,
        about(
            "`closed-loop`: one box of bandwidth, damping and integral rate per joint for "
            "every controller; `relative`: ×/÷ `spread` of each file's values"
        ),
    ] = PROTOCOL["boxes"]
    spread: Annotated[
        float,
        about(
            "the factor of the relative box (and of the closed-loop box's entries without a "
            "closed-loop meaning)",
            unit=DIMENSIONLESS,
        ),
    ] = PROTOCOL["spread"]
    objective: Annotated[
        str,
        about("the tuning objective, `pdrbf tune --objective`'s syntax (penalties included)"),
    ] = PROTOCOL["objective"]
    params: Annotated[
        list[str] | None,
        about("the parameters tuned (default: every one each controller can tune)"),
    ] = None
    index: Annotated[IndexName, about("the index compared")] = PROTOCOL["index"]
    perturb_only: PerturbOnly = None
    vary: VaryRanges = None

    @field_validator("tests")
    @classmethod
    def _some_test(cls, value: list[str | StudyTest]) -> list[str | StudyTest]:
        if not value:
            raise ValueError("list at least one experiment file")
        return value


class StudyFile(_Strict):
    """A study file: one ``[benchmark]`` table (see the module docstring)."""

    benchmark: Annotated[BenchmarkTable, about("the comparison and its protocol")]


@dataclass(frozen=True)
class Study:
    """A validated study file.

    Attributes:
        source: The file.
        sha256: Its content's SHA-256 (hex), recorded with the results.
        table: Its ``[benchmark]`` table.
    """

    source: Path
    sha256: str
    table: BenchmarkTable

    @property
    def given(self) -> frozenset[str]:
        """The keys the file sets (the rest are defaults)."""
        return frozenset(self.table.model_fields_set)

    def test_files(self) -> list[str]:
        """The tests' experiment files as the study writes them (relative to it)."""
        return [test if isinstance(test, str) else test.file for test in self.table.tests]

    def tests(self) -> list[Path]:
        """The experiment files, resolved against the study file's folder."""
        return [(self.source.parent / test).resolve() for test in self.test_files()]

    def test_sets(self) -> list[tuple[str, ...]]:
        """Each test's own ``set`` (its table form's; empty for a test given as a string),
        in the order of :meth:`tests`."""
        return [
            () if isinstance(test, str) or test.set is None else tuple(test.set)
            for test in self.table.tests
        ]


def is_study(raw: Mapping[str, Any]) -> bool:
    """Whether the TOML table ``raw`` is a study file's (a top-level ``[benchmark]``)."""
    return isinstance(raw.get(STUDY_TABLE), Mapping)


def read_study(path: str | Path) -> Study | None:
    """The study file at ``path``, or None when it is not one (an experiment file).

    Raises:
        ConfigError: an unreadable file, or a study that does not validate (one line naming
            the file and key).
    """
    path = Path(path)
    raw = read_toml(path)
    if not is_study(raw):
        return None
    try:
        table = StudyFile.model_validate(raw).benchmark
    except ValidationError as exc:
        raise explain(exc, StudyFile, raw, path) from exc
    return Study(path, file_sha256(path), table)


@dataclass(frozen=True)
class Comparison:
    """What one ``pdrbf benchmark`` compares, and how.

    Attributes:
        files: The tests' experiment files.
        controllers: Only these controllers of the tests, in this order (None: all).
        reference: The controller compared against (None: the first).
        overrides: ``KEY=VALUE`` assignments applied to every test, in order: the study's
            ``set``, then ``--set``.
        protocol: The protocol (not yet checked: :func:`~pdrbf_pin.benchmark.
            check_benchmark` does, :meth:`blamed` names the file's key in its errors).
        settings: Each setting's origin: :data:`FROM_STUDY`, :data:`FROM_OPTION` or
            :data:`FROM_DEFAULT` (``set`` and ``vary`` given in both: both, in that order).
        study: The study file, if any.
        test_sets: Each test's own ``KEY=VALUE`` assignments (a study's table-form test),
            one tuple per item of :attr:`files` (empty: none); ``()``: no test has any.
            :meth:`test_overrides` places them between the study's ``set`` and ``--set``.
    """

    files: tuple[Path, ...]
    controllers: tuple[str, ...] | None
    reference: str | None
    overrides: tuple[str, ...]
    protocol: Protocol
    settings: dict[str, str] = field(default_factory=dict)
    study: Study | None = None
    test_sets: tuple[tuple[str, ...], ...] = ()

    def _study_set(self) -> tuple[str, ...]:
        """The study's own ``set``, which :attr:`overrides` begins with (the rest are the
        command line's)."""
        if self.study is None or not self.study.table.set or not self._from_study("set"):
            return ()
        return tuple(self.study.table.set)

    def _test_set(self, number: int) -> tuple[str, ...]:
        return self.test_sets[number] if self.test_sets else ()

    def test_overrides(self, number: int) -> tuple[str, ...]:
        """The ``KEY=VALUE`` assignments test ``number`` (an index of :attr:`files`) is
        loaded with, in the order applied: the study's ``set``, the test's own, ``--set``
        (so the command line wins over the test's set, which wins over the study's)."""
        study_set = self._study_set()
        return (
            *self.overrides[: len(study_set)],
            *self._test_set(number),
            *self.overrides[len(study_set) :],
        )

    @property
    def origin(self) -> dict[str, Any]:
        """Where the settings came from (:attr:`~pdrbf_pin.benchmark.Benchmark.origin`):
        ``study`` (its file and SHA-256, or None), ``settings`` (each setting's origin) and
        ``tests`` (per test, in order: its ``file`` and its own ``set``, a list, empty but
        for a study's table-form test)."""
        study = self.study
        return {
            "study": None
            if study is None
            else {"file": str(study.source), "sha256": study.sha256},
            "settings": dict(self.settings),
            "tests": [
                {"file": str(path), "set": list(self._test_set(number))}
                for number, path in enumerate(self.files)
            ],
        }

    def _from_study(self, name: str) -> bool:
        return self.study is not None and self.settings.get(name, "").startswith(FROM_STUDY)

    def blamed(self, exc: ConfigError) -> ConfigError:
        """``exc`` about a setting the study file gave, as an error of that file and its
        key (``benchmark.plants``); any other error as it is."""
        if self.study is None or exc.source is not None or exc.field is None:
            return exc
        # The setting is the field's first word: "vary events.0.mass" is of vary.
        head = re.match(r"[A-Za-z_]*", exc.field).group()  # type: ignore[union-attr]
        rest = exc.field[len(head) :].replace(" ", ".", 1)
        name = {"files": "tests", "overrides": "set"}.get(head, head)
        if not self._from_study(name):
            return exc
        return type(exc)(
            exc.message,
            source=self.study.source,
            field=f"{STUDY_TABLE}.{name}{rest}",
            value=exc.value,
        )

    def _set_blamed(self, exc: ConfigError, number: int) -> ConfigError:
        """``exc``, raised loading test ``number``, as an error of the study file when one
        of its assignments is at fault: of the test's own ``set``
        (``benchmark.tests[N].set``) or of the study's ``set`` (``benchmark.set``), whichever
        set the key last and was not replaced by a ``--set``; else as it is."""
        if self.study is None:
            return exc
        study_set = self._study_set()
        test_set = self._test_set(number)
        given = self.overrides[len(study_set) :]

        def keys(assignments: Sequence[str]) -> set[str]:
            return {assignment.partition("=")[0].strip() for assignment in assignments}

        # A malformed assignment stops the loading where it is applied: the study's set
        # first. A bad value is the one that stayed: the last set to give the key.
        if exc.field == "overrides":
            in_study, in_test = exc.value in study_set, exc.value in test_set
        else:
            in_test = exc.field in keys(test_set) - keys(given)
            in_study = not in_test and exc.field in keys(study_set) - keys(given)
        if in_study:
            blamed = f"{STUDY_TABLE}.set"
        elif in_test:
            blamed = f"{STUDY_TABLE}.tests[{number}].set"
        else:
            return exc
        where = "" if exc.field == "overrides" else f"{exc.field}: "
        return type(exc)(
            f"{where}{exc.message} (in {self.files[number].name})",
            source=self.study.source,
            field=blamed,
            value=exc.value,
        )

    def _check_names(self, experiments: Sequence[Experiment]) -> None:
        """Refuse two tests of a study with the same experiment name: the benchmark tells
        its tests apart by it (the table's rows, the checkpoints' files)."""
        if self.study is None:
            return
        first: dict[str, int] = {}
        for number, experiment in enumerate(experiments):
            earlier = first.setdefault(experiment.name, number)
            if earlier != number:
                raise ConfigError(
                    f"tests {earlier} and {number} are both named {experiment.name!r}; give "
                    "each a name= in its set (tests = [{ file = ..., set = "
                    '["name=..."] }])',
                    source=self.study.source,
                    field=f"{STUDY_TABLE}.tests",
                    value=experiment.name,
                )

    def setups(self) -> list[Setup]:
        """The tests, built (their overrides applied, their controllers chosen).

        Each test is loaded with :meth:`test_overrides` (the study's ``set``, the test's
        own, ``--set``).

        Raises:
            ConfigError: a test file that is missing or does not validate (naming it), a
                controller it does not have, or two tests of a study with the same name.
        """
        experiments = []
        for number, path in enumerate(self.files):
            try:
                experiments.append(Experiment.load(path, self.test_overrides(number)))
            except MissingFileError as exc:
                if self.study is None or exc.source != str(path):
                    raise
                raise MissingFileError(
                    f"{self.study.test_files()[number]}: file not found",
                    source=self.study.source,
                    field=f"{STUDY_TABLE}.tests",
                ) from exc
            except ConfigError as exc:
                raise self._set_blamed(exc, number) from exc
        self._check_names(experiments)
        setups = []
        for path, experiment in zip(self.files, experiments, strict=True):
            if self.controllers is not None:
                where = self._from_study("controllers")
                try:
                    experiment = experiment.with_controllers(
                        self.controllers,
                        field=f"{STUDY_TABLE}.controllers" if where else "--controllers",
                    )
                except ConfigError as exc:
                    if not where or self.study is None:
                        raise
                    raise ConfigError(
                        f"{exc.message} (in {path.name})",
                        source=self.study.source,
                        field=exc.field,
                        value=exc.value,
                    ) from exc
            setups.append(experiment.build())
        return setups


def comparison(
    files: Sequence[str | Path],
    options: Mapping[str, Any],
    given: Collection[str],
) -> Comparison:
    """The comparison of ``pdrbf benchmark FILE...``: the FILEs are the tests, or one study
    file (:func:`read_study`) states them and the rest.

    Args:
        files: The command's FILE arguments.
        options: The command's options by the study's key (``plants``, ``tuning_seeds``,
            ``set`` for ``--set``; ``params``, ``controllers``, ``perturb_only``: lists or
            None; ``vary``: :class:`~pdrbf_pin.events.EventRange` items).
        given: The keys of ``options`` given on the command line (the others' values are
            the command's defaults, which give way to the study's and the protocol's).

    Raises:
        ConfigError: a study file among other files, or one that does not validate.
    """
    studies = [(path, read_study(path)) for path in files]
    found = [study for _, study in studies if study is not None]
    if found and len(files) > 1:
        raise ConfigError(
            f"{found[0].source} is a study file: give it alone (its [{STUDY_TABLE}] tests "
            "are the tests)",
            field="files",
        )
    study = found[0] if found else None
    in_file = study.given if study is not None else frozenset()
    settings: dict[str, str] = {}
    values: dict[str, Any] = {}
    table = study.table if study is not None else None
    for name in ("controllers", "reference", *PROTOCOL):
        if name in ("perturb_only", "vary"):
            continue
        if name in given:
            values[name], settings[name] = options[name], FROM_OPTION
        elif table is not None and name in in_file:
            values[name], settings[name] = getattr(table, name), FROM_STUDY
        else:
            values[name], settings[name] = PROTOCOL.get(name), FROM_DEFAULT
    # What a plant varies: --perturb-only replaces the file's globs; --vary adds to its
    # ranges (the same key: replaced), as the command's options do an experiment's
    # [montecarlo].
    if "perturb_only" in given:
        perturb_only, settings["perturb_only"] = options["perturb_only"], FROM_OPTION
    elif table is not None and "perturb_only" in in_file:
        perturb_only, settings["perturb_only"] = table.perturb_only, FROM_STUDY
    else:
        perturb_only, settings["perturb_only"] = None, FROM_DEFAULT
    ranges: dict[str, EventRange] = {}
    origins = []
    if table is not None and "vary" in in_file:
        try:
            drawn = MonteCarloConfig(perturb_only=table.perturb_only, vary=table.vary)
            ranges.update({item.key: item for item in drawn.ranges()})
        except ConfigError as exc:
            assert study is not None
            raise ConfigError(
                exc.message, source=study.source, field=f"{STUDY_TABLE}.{exc.field}"
            ) from exc
        origins.append(FROM_STUDY)
    if "vary" in given and options["vary"]:
        ranges.update({item.key: item for item in options["vary"]})
        origins.append(FROM_OPTION)
    settings["vary"] = ", ".join(origins) or FROM_DEFAULT
    overrides: list[str] = []
    origins = []
    if table is not None and table.set:
        overrides += table.set
        origins.append(FROM_STUDY)
    if "set" in given and options["set"]:
        overrides += options["set"]
        origins.append(FROM_OPTION)
    settings["set"] = ", ".join(origins) or FROM_DEFAULT
    test_sets: tuple[tuple[str, ...], ...] = ()
    if study is not None:
        tests, settings["tests"] = tuple(study.tests()), FROM_STUDY
        if any(study.test_sets()):
            test_sets = tuple(study.test_sets())
    else:
        tests, settings["tests"] = tuple(Path(path) for path in files), FROM_OPTION

    def listed(items: Sequence[str] | None) -> tuple[str, ...] | None:
        return None if items is None else tuple(items)

    protocol = Protocol(
        **{
            name: values[name]
            for name in PROTOCOL
            if name not in ("params", "perturb_only", "vary")
        },
        params=listed(values["params"]),
        perturb_only=listed(perturb_only),
        vary=tuple(ranges.values()),
    )
    return Comparison(
        files=tests,
        controllers=listed(values["controllers"]),
        reference=values["reference"],
        overrides=tuple(overrides),
        protocol=protocol,
        settings=settings,
        study=study,
        test_sets=test_sets,
    )
