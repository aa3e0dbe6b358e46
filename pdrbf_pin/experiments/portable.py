"""An experiment that carries the files it reads: for results directories that can be moved,
and for cluster tasks whose workers never read the client's files.

A resolved experiment names its files by absolute path: the plant's and the nominal model's
URDF, a CSV reference's samples, and each custom controller's ``.py``.
:meth:`PortableExperiment.of` takes their contents instead, each under a name in
:data:`INPUTS` (``inputs/plant.urdf``, ``inputs/my_controllers.py``), with its SHA-256
recorded beside it in the experiment (``plant.sha256``, ``reference.sha256``,
``controllers.NAME.sha256``). A run that tracked a Python reference carries its samples
instead (:meth:`PortableExperiment.with_samples`). A custom controller named by module
(``package.module:Class``) is carried by name, with the digest of the module's file: a
worker must have the same module installed.

* A results directory writes the files under its ``inputs/`` and an ``experiment.toml`` that
  names them relative to itself (:meth:`PortableExperiment.write`): it works where it is
  moved or copied.
* A task carries a :class:`PortableExperiment`; a worker writes the files once into its own
  cache (:func:`input_cache`, keyed by the digest of the whole) and builds the setup once per
  process (:meth:`PortableExperiment.setup`).

Loading checks every recorded digest: a file with other content is an error naming it,
never used. The meshes a URDF names are not carried (the simulation needs none): the
portable form keeps the original URDF's folder among its ``package_dirs``, so ``view`` finds
them there on the same machine; elsewhere, ``view --package-dir`` says where they are.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import stat
import tempfile
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._io import OutputError, atomic_write_bytes, writing
from ..controllers.custom import split_spec
from ..digests import module_file, sha256_bytes, sha256_file
from ..errors import ConfigError, MissingFileError, SimulationError

if TYPE_CHECKING:
    from .config import Experiment, Setup

#: The folder of a results directory (and of a worker's cache entry) that holds the inputs.
INPUTS = "inputs"
#: Setups a worker process keeps built, by digest (tuning evaluates one setup many times).
CACHED_SETUPS = 8


def _unique(name: str, taken: dict[str, str], digest: str) -> str:
    """``name``, or ``stem-2.suffix`` … when another content already has it."""
    candidate, counter = name, 1
    while taken.get(candidate, digest) != digest:
        counter += 1
        stem, dot, suffix = name.rpartition(".")
        candidate = f"{stem}-{counter}.{suffix}" if dot else f"{name}-{counter}"
    taken[candidate] = digest
    return candidate


def portable_setup(setup: Setup, command: str) -> PortableExperiment:
    """The portable form of ``setup``'s experiment, for ``command`` (e.g. "a Monte Carlo
    sweep"), whose workers rebuild the experiment from it.

    It carries this process's dynamics path (:func:`~pdrbf_pin.plant.dynamics_path`): a
    worker on the other one (no compiler there, or another ``PDRBF_KERNELS``) refuses to
    run, rather than mix into one table runs that agree with these to round-off only.

    Raises:
        ConfigError: ``setup`` tracks a Python reference (:meth:`Setup.with_reference`): its
            function does not travel, and a worker would silently track the file's.
    """
    if setup.python_reference:
        function = setup.reference.describe().get("function", "a Python function")
        raise ConfigError(
            f"{command} rebuilds the experiment from its file on each worker, so it cannot "
            f"track the Python reference {function}; give the file a csv or waypoints "
            "reference instead",
            field="reference",
        )
    from ..plant import dynamics_path

    return replace(
        PortableExperiment.of(setup.experiment), dynamics=dynamics_path(setup.plant.model)
    )


@dataclass(frozen=True)
class PortableExperiment:
    """A resolved experiment whose files travel with it, by content.

    Attributes:
        raw: The experiment as a table, each file it reads named ``inputs/NAME`` (relative
            to wherever the inputs are written), with its ``sha256`` beside it.
        files: ``(NAME, content)`` of each file, in a fixed order.
        source: Where the experiment was read (named in error messages; never read).
        dynamics: ``"generated"`` or ``"numeric"``: the dynamics every process that builds it
            must run on (:meth:`setup` checks); ``None``: any.
    """

    raw: dict[str, Any]
    files: tuple[tuple[str, bytes], ...]
    source: str | None = None
    dynamics: str | None = None

    @classmethod
    def of(cls, experiment: Experiment) -> PortableExperiment:
        """The portable form of ``experiment`` (its files read now).

        Raises:
            MissingFileError: a file it names is gone.
        """
        raw = experiment.to_dict()
        contents: dict[str, bytes] = {}
        taken: dict[str, str] = {}

        def carry(path: Path, name: str) -> tuple[str, str]:
            data = _read(path)
            digest = sha256_bytes(data)
            same = [known for known, other in taken.items() if other == digest]
            unique = same[0] if same else _unique(name, taken, digest)  # one copy per content
            contents[unique] = data
            return f"{INPUTS}/{unique}", digest

        for section in ("plant", "nominal"):
            table = raw[section]
            if "urdf" in table:
                original = Path(table["urdf"])
                table["urdf"], table["sha256"] = carry(original, f"{section}.urdf")
                # The meshes stay where they are: the copy resolves package:// paths from
                # the original's folder, as the original did (where that folder exists).
                table.setdefault("package_dirs", [str(original.parent)])
        reference = raw["reference"]
        if reference.get("kind") == "csv":
            path = Path(reference["file"])
            reference["file"], reference["sha256"] = carry(path, path.name)
        for table in raw["controllers"].values():
            if table.get("type") != "custom":
                continue
            where, class_name, is_file = split_spec(table["class"])
            if is_file:
                path = Path(where)
                relative, table["sha256"] = carry(path, path.name)
                table["class"] = f"{relative}:{class_name}"
            else:
                found = module_file(where)
                if found is not None:
                    table["sha256"] = sha256_file(found)
        source = str(experiment.source) if experiment.source else None
        return cls(raw, tuple(sorted(contents.items())), source)

    def with_samples(self, text: str, notes: dict[str, str]) -> PortableExperiment:
        """This experiment tracking the samples ``text`` (a CSV of
        :func:`~pdrbf_pin.trajectories.samples_csv`) as ``inputs/reference.csv``, its
        reference table replaced by ``kind = "csv"`` naming it (so that the experiment
        reruns what ran), ``notes`` added to its provenance."""
        data = text.encode("utf-8")
        digest = sha256_bytes(data)
        taken = {name: sha256_bytes(content) for name, content in self.files}
        name = _unique("reference.csv", taken, digest)
        raw = {**self.raw, "provenance": {**self.raw.get("provenance", {}), **notes}}
        raw["reference"] = {"kind": "csv", "file": f"{INPUTS}/{name}", "sha256": digest}
        files = dict(self.files)
        files[name] = data
        return PortableExperiment(raw, tuple(sorted(files.items())), self.source, self.dynamics)

    @functools.cached_property
    def digest(self) -> str:
        """SHA-256 of the experiment and its files together (the cache key)."""
        hasher = hashlib.sha256(json.dumps(self.raw, sort_keys=True).encode("utf-8"))
        for name, data in self.files:
            hasher.update(f"\0{name}\0{len(data)}\0".encode())
            hasher.update(data)
        return hasher.hexdigest()

    def toml(self) -> str:
        """The experiment as TOML, its files named relative to a folder holding ``inputs/``."""
        import tomli_w

        return tomli_w.dumps(self.raw)

    def write_inputs(self, directory: Path) -> None:
        """Write the files under ``directory/inputs/`` (atomically, each)."""
        for name, data in self.files:
            atomic_write_bytes(directory / INPUTS / name, data)

    def write(self, directory: Path, name: str = "experiment.toml") -> None:
        """Write ``directory/NAME`` and its inputs: a folder that can be moved as a whole."""
        from .._io import atomic_write_text

        self.write_inputs(directory)
        atomic_write_text(directory / name, self.toml())

    def experiment(self) -> Experiment:
        """The experiment, its files taken from this process's cache (written there first)."""
        from .config import Experiment

        base = input_cache(self)
        source = Path(self.source) if self.source else None
        return Experiment.from_dict(self.raw, source=source, base=base)

    def setup(self) -> Setup:
        """The experiment built, once per process and digest (see :data:`CACHED_SETUPS`).

        Raises:
            SimulationError: this process's dynamics are not :attr:`dynamics`.
        """
        built = self._built()
        if self.dynamics is not None:
            from ..plant import dynamics_path

            here = dynamics_path(built.plant.model)
            if here != self.dynamics:
                raise SimulationError(
                    f"{self.source or 'the experiment'}: this worker's dynamics are {here}, "
                    f"the runs' are {self.dynamics}; the two agree to round-off, not bit for "
                    "bit, so one table does not mix them: give every worker the same "
                    "PDRBF_KERNELS and a C++ compiler, or run with PDRBF_KERNELS=numeric",
                    field="PDRBF_KERNELS",
                )
        return built

    def _built(self) -> Setup:
        built = _SETUPS.get(self.digest)
        if built is None:
            built = self.experiment().build()
            _SETUPS[self.digest] = built
            while len(_SETUPS) > CACHED_SETUPS:
                _SETUPS.popitem(last=False)
        else:
            _SETUPS.move_to_end(self.digest)
        return built


#: This process's built setups, by digest, least recently used first (a worker's tasks of
#: one sweep share one setup: its models are loaded once).
_SETUPS: OrderedDict[str, Setup] = OrderedDict()


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError as exc:
        raise MissingFileError("file not found", source=path) from exc


def cache_root() -> Path:
    """This user's folder of carried inputs on this machine (created private, 0700).

    Raises:
        OutputError: the folder exists but belongs to another user or others may write to
            it (its files are imported as code: another user could swap them).
    """
    root = Path(tempfile.gettempdir()) / f"pdrbf-inputs-{os.getuid()}"
    with writing(root):
        root.mkdir(mode=0o700, exist_ok=True)
        info = os.lstat(root)
    if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o022:
        raise OutputError(
            "is not a private folder of this user (owner, type or mode); refusing to keep "
            "carried inputs there",
            source=root,
        )
    return root


def input_cache(portable: PortableExperiment) -> Path:
    """The folder holding ``inputs/`` of ``portable`` on this machine: written once per
    digest; a file that is missing or whose content differs (a corrupt entry) is rewritten."""
    folder = cache_root() / portable.digest[:32]
    for name, data in portable.files:
        path = folder / INPUTS / name
        try:
            if path.read_bytes() == data:
                continue
        except OSError:
            pass
        atomic_write_bytes(path, data)
    return folder
