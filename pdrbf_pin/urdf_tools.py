"""Reading a URDF's physical parameters and writing perturbed URDFs (with yourdfpy, the
reader of :func:`pdrbf_pin.model.urdf_parameters`).

Parameters are addressed by flat names ``ELEMENT.PARAM``:

=========  =====================================================  ==========
element    PARAM                                                  unit
=========  =====================================================  ==========
link       ``mass``                                               kg
link       ``com_x``, ``com_y``, ``com_z`` (inertial origin)      m
link       ``ixx``, ``ixy``, ``ixz``, ``iyy``, ``iyz``, ``izz``   kg·m²
joint      ``damping``, ``friction``                              N·m·s/rad
joint      ``origin_x``, ``origin_y``, ``origin_z``               m
=========  =====================================================  ==========

A joint's origin is where it sits in its parent link, so ``joint2.origin_x`` is the paper's
L1 and ``tool_joint.origin_x`` its L2.

Random perturbations draw every inertial parameter and every damping uniformly in
``value · [1 - P, 1 + P]`` (zeros stay zero; massless frame links are left alone). A link
whose perturbed inertia is not positive-definite or breaks the triangle inequality has its
six inertia factors drawn again, from the same seeded stream, until it is valid: rejection
sampling, so valid samples keep the uniform distribution restricted to the physically valid
set. With ``include_lengths`` the joint origins (link lengths) are drawn too.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write_text, results_directory, write_file
from .errors import PerturbationError, UrdfError
from .model import check_inertia, load_urdf_robot, urdf_parameters, validate_urdf

LINK_PARAMS = ("mass", "com_x", "com_y", "com_z", "ixx", "ixy", "ixz", "iyy", "iyz", "izz")
JOINT_PARAMS = ("damping", "friction", "origin_x", "origin_y", "origin_z")
INERTIA_PARAMS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_INERTIA_INDEX = {
    "ixx": (0, 0),
    "ixy": (0, 1),
    "ixz": (0, 2),
    "iyy": (1, 1),
    "iyz": (1, 2),
    "izz": (2, 2),
}
#: Draws allowed for one link's inertia before a random perturbation gives up.
MAX_INERTIA_DRAWS = 10_000


def _load(path: Path) -> Any:
    """The URDF as yourdfpy reads it (:func:`pdrbf_pin.model.load_urdf_robot`)."""
    return load_urdf_robot(path, path)


def read_parameters(path: str | Path) -> dict[str, float]:
    """All perturbable parameters of a URDF, by flat name (see the module docstring), read by
    :func:`pdrbf_pin.model.urdf_parameters`: the one reader, which
    :class:`~pdrbf_pin.model.ArmModel` describes its model with too."""
    return urdf_parameters(_load(Path(path)).robot)


def _apply(robot: Any, values: Mapping[str, float]) -> None:
    import yourdfpy

    links = {link.name: link for link in robot.links}
    joints = {joint.name: joint for joint in robot.joints}
    for key, value in values.items():
        element, param = key.rsplit(".", 1)
        if element in links:
            inertial = links[element].inertial
            if param == "mass":
                inertial.mass = value
            elif param.startswith("com_"):
                inertial.origin[" xyz".index(param[-1]) - 1, 3] = value
            else:
                row, column = _INERTIA_INDEX[param]
                inertial.inertia[row, column] = inertial.inertia[column, row] = value
        else:
            joint = joints[element]
            if param.startswith("origin_"):
                if joint.origin is None:
                    joint.origin = np.eye(4)
                joint.origin[" xyz".index(param[-1]) - 1, 3] = value
            else:
                if joint.dynamics is None:
                    joint.dynamics = yourdfpy.Dynamics(damping=0.0, friction=0.0)
                setattr(joint.dynamics, param, value)


def _check_keys(values: Mapping[str, Any], known: Mapping[str, float], where: str) -> None:
    for key in values:
        if key not in known:
            element = key.rsplit(".", 1)[0] if "." in key else key
            elements = sorted({name.rsplit(".", 1)[0] for name in known})
            if element not in elements:
                raise PerturbationError(
                    f"unknown link or joint {element!r}; expected one of {', '.join(elements)}",
                    field=f"{where} {key}",
                )
            params = sorted(name.rsplit(".", 1)[1] for name in known if name.startswith(element))
            raise PerturbationError(
                f"unknown parameter; {element!r} has {', '.join(params)}", field=f"{where} {key}"
            )


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PerturbationError(f"expected a number, got {value!r}", field=where)
    if not math.isfinite(value):
        raise PerturbationError(f"expected a finite number, got {value!r}", field=where)
    return float(value)


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"link1": {"mass": 1.2}}`` → ``{"link1.mass": 1.2}`` (TOML tables to flat names)."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


@dataclass(frozen=True)
class Perturbation:
    """A deterministic perturbation: absolute values, then relative scales.

    Attributes:
        values: Flat name → new value (units of the parameter).
        scales: Flat name → factor applied after ``values``.
    """

    values: Mapping[str, float] = field(default_factory=dict)
    scales: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def from_tables(
        cls, values: Mapping[str, Any] | None = None, scales: Mapping[str, Any] | None = None
    ) -> Perturbation:
        """From TOML-like nested tables or flat dictionaries; checks the values are numbers."""
        flat_values = {
            key: _number(value, f"set {key}") for key, value in flatten(values or {}).items()
        }
        flat_scales = {
            key: _number(value, f"scale {key}") for key, value in flatten(scales or {}).items()
        }
        return cls(flat_values, flat_scales)

    def resolve(self, original: Mapping[str, float]) -> dict[str, float]:
        """The new value of every parameter this perturbation touches."""
        _check_keys(self.values, original, "set")
        _check_keys(self.scales, original, "scale")
        resolved = dict(self.values)
        for key, factor in self.scales.items():
            resolved[key] = resolved.get(key, original[key]) * factor
        return resolved


def _render(robot_urdf: Any, source: Path, destination: Path, header: str) -> str:
    from lxml import etree

    _relocate_meshes(robot_urdf.robot, source.parent, destination.parent)
    tree = robot_urdf.write_xml()
    root = tree.getroot()
    root.addprevious(etree.Comment(f" {header} "))
    etree.indent(tree, space="  ")
    body: bytes = etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="utf-8")
    return body.decode("utf-8")


def _relocate_meshes(robot: Any, old_dir: Path, new_dir: Path) -> None:
    """Keep relative mesh paths valid from the new file's folder (package:// is kept as is)."""
    for link in robot.links:
        for item in [*link.visuals, *link.collisions]:
            mesh = getattr(item.geometry, "mesh", None) if item.geometry is not None else None
            if mesh is None or "://" in mesh.filename or os.path.isabs(mesh.filename):
                continue
            target = (old_dir / mesh.filename).resolve()
            mesh.filename = os.path.relpath(target, new_dir.resolve())


def _validated_text(text: str, named: Path) -> str:
    """``text`` once it validates as a URDF; an error names the file ``named``."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    validate_urdf(root, named)
    return text


def perturb_urdf(
    source: str | Path,
    destination: str | Path,
    perturbation: Perturbation,
    *,
    note: str = "",
    force: bool = False,
) -> dict[str, float]:
    """Write ``source`` with ``perturbation`` applied to ``destination`` (atomically).

    The file starts with a generated-file comment; an existing ``destination`` without one
    (a file the toolkit did not write) is not replaced unless ``force``. A replaced file keeps
    its permissions.

    Returns:
        The new values of the perturbed parameters.

    Raises:
        PerturbationError: unknown element or parameter.
        UrdfError: unreadable source, or a result that is not physically valid.
        OutputExistsError: ``destination`` is a file the toolkit did not write.
    """
    source = Path(source)
    destination = Path(destination)
    urdf = _load(source)
    resolved = perturbation.resolve(urdf_parameters(urdf.robot))
    _apply(urdf.robot, resolved)
    header = f"Generated by `pdrbf perturb` from {source.name}{'; ' + note if note else ''}."
    # An invalid result is the input's problem (the values given for it), named as such.
    text = _validated_text(_render(urdf, source, destination, header), source)
    write_file(destination, text, force=force)
    return resolved


@dataclass(frozen=True)
class RandomPerturbation:
    """Uniform relative perturbation of every inertial parameter and damping.

    Attributes:
        fraction: P in (0, 1): each parameter is drawn in value·[1 - P, 1 + P].
        include_lengths: Also perturb joint origins (link lengths).
        only: fnmatch globs over the flat names (``*.mass``, ``link2.*``): only the
            parameters matching one are drawn (empty: all). A link's inertia is drawn as six
            factors either way (the unmatched ones left at 1), so that it stays physical.
    """

    fraction: float
    include_lengths: bool = False
    only: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction < 1.0:
            raise PerturbationError(
                f"expected a fraction in (0, 1), got {self.fraction}", field="random"
            )

    def perturbable(self, original: Mapping[str, float]) -> list[str]:
        """Parameters drawn: those of links with mass (massless frames stay as they are),
        joint damping, non-zero Coulomb friction, and link lengths if asked."""
        keep = {"mass", "damping", "com_x", "com_y", "com_z", *INERTIA_PARAMS}
        if self.include_lengths:
            keep |= {"origin_x", "origin_y", "origin_z"}
        massless = {
            key.rsplit(".", 1)[0]
            for key, value in original.items()
            if key.endswith(".mass") and value == 0.0
        }
        # Coulomb friction is drawn where the arm has some (±P of 0 is 0: skipping zeros keeps
        # the draws, hence the tables, of frictionless arms as they were).
        return [
            key
            for key in original
            if key.rsplit(".", 1)[0] not in massless
            and (
                key.rsplit(".", 1)[1] in keep
                or (key.endswith(".friction") and original[key] != 0.0)
            )
            and (not self.only or any(fnmatch.fnmatchcase(key, glob) for glob in self.only))
        ]

    def sample(self, original: Mapping[str, float], rng: np.random.Generator) -> dict[str, float]:
        """One physically valid sample of new values for :meth:`perturbable` parameters."""
        keys = self.perturbable(original)
        sampled: dict[str, float] = {}
        for key in keys:
            if key.rsplit(".", 1)[1] not in INERTIA_PARAMS:
                sampled[key] = original[key] * (1.0 + rng.uniform(-self.fraction, self.fraction))
        chosen = set(keys)
        links = sorted(
            {key.rsplit(".", 1)[0] for key in keys if key.rsplit(".", 1)[1] in INERTIA_PARAMS}
        )
        for link in links:
            full = {f"{link}.{name}": original[f"{link}.{name}"] for name in INERTIA_PARAMS}
            for _ in range(MAX_INERTIA_DRAWS):
                factors = 1.0 + rng.uniform(-self.fraction, self.fraction, size=6)
                candidate = {  # all six without `only`; else the matched ones
                    key: float(full[key] * factor)
                    for key, factor in zip(full, factors, strict=True)
                    if key in chosen
                }
                try:
                    check_inertia(_inertia_of({**full, **candidate}, link), link, "sample")
                except UrdfError:
                    continue
                sampled.update(candidate)
                break
            else:
                raise PerturbationError(
                    f"no valid inertia in {MAX_INERTIA_DRAWS} draws at ±{self.fraction:g}",
                    field=f"link {link!r}",
                )
        return {key: sampled[key] for key in original if key in sampled}


def _inertia_of(values: Mapping[str, float], link: str) -> np.ndarray:
    inertia = np.empty((3, 3))
    for name, (row, column) in _INERTIA_INDEX.items():
        inertia[row, column] = inertia[column, row] = values[f"{link}.{name}"]
    return inertia


def perturb_random(
    source: str | Path,
    out_dir: str | Path,
    perturbation: RandomPerturbation,
    *,
    count: int,
    seed: int,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Write ``count`` randomly perturbed copies of ``source`` and a manifest into ``out_dir``.

    The directory is built aside and moved into place only when every file is written, so an
    interrupted run leaves nothing half-written. ``out_dir`` may be new, empty or an earlier
    output of the toolkit; anything else is refused unless ``force`` (see
    :func:`pdrbf_pin._io.check_output`).

    Returns:
        One manifest row per sample: ``sample``, ``file`` and every sampled value.
    """
    if count < 1:
        raise PerturbationError(f"expected a count >= 1, got {count}", field="count")
    source = Path(source)
    out_dir = Path(out_dir)
    original = urdf_parameters(_load(source).robot)
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    with results_directory(out_dir, "perturb", force=force) as staging:
        for index in range(count):
            values = perturbation.sample(original, rng)
            name = f"{source.stem}_{index:04d}.urdf"
            urdf = _load(source)
            _apply(urdf.robot, values)
            header = (
                f"Generated by `pdrbf perturb` (random P={perturbation.fraction:g}, "
                f"seed {seed}) from {source.name}, sample {index}."
            )
            text = _validated_text(_render(urdf, source, out_dir / name, header), out_dir / name)
            atomic_write_text(staging / name, text)
            rows.append({"sample": index, "file": name, **values})
        manifest = {
            "source": str(source.resolve()),
            "fraction": perturbation.fraction,
            "seed": seed,
            "count": count,
            "nominal": {key: original[key] for key in perturbation.perturbable(original)},
            "samples": rows,
        }
        atomic_write_text(staging / "manifest.json", json.dumps(manifest, indent=2) + "\n")
        atomic_write_text(staging / "manifest.csv", _csv(rows))
    return rows


def _csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


@dataclass(frozen=True)
class PerturbationSpec:
    """A perturbation spec file (TOML): source, output and the perturbation.

    File format (paths relative to the spec file)::

        source = "../../urdf/arm2dof.urdf"
        output = "../../urdf/arm2dof_table7.urdf"
        note = "Table 7"
        [set.link1]
        mass = 1.2
        [scale.joint1]
        damping = 0.7
    """

    path: Path
    source: Path
    output: Path
    perturbation: Perturbation
    note: str = ""

    @classmethod
    def load(cls, path: str | Path) -> PerturbationSpec:
        import tomllib

        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise PerturbationError("file not found", source=path) from None
        except tomllib.TOMLDecodeError as exc:
            raise PerturbationError(f"malformed TOML ({exc})", source=path) from None
        allowed = {"source", "output", "note", "set", "scale"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise PerturbationError(
                f"unknown keys {unknown}; expected {sorted(allowed)}", source=path
            )
        for key in ("source", "output"):
            if not isinstance(data.get(key), str):
                raise PerturbationError("expected a path string", source=path, field=key)
        try:
            perturbation = Perturbation.from_tables(data.get("set"), data.get("scale"))
        except PerturbationError as exc:
            raise PerturbationError(exc.message, source=path, field=exc.field) from None
        return cls(
            path=path,
            source=(path.parent / data["source"]).resolve(),
            output=(path.parent / data["output"]).resolve(),
            perturbation=perturbation,
            note=str(data.get("note", "")),
        )

    def write(self, output: str | Path | None = None, *, force: bool = False) -> dict[str, float]:
        """Apply the spec; write ``output`` (default: the spec's own output path)."""
        return perturb_urdf(
            self.source, output or self.output, self.perturbation, note=self.note, force=force
        )
