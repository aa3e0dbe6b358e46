"""docs/experiment-files.md and the JSON Schema of `pdrbf schema`, both generated from the
pydantic schema: current, complete (units, examples), and agreeing with what is accepted."""

from __future__ import annotations

import copy
import glob
import json
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import jsonschema
import pytest
from conftest import REPO, pdrbf
from pydantic import BaseModel, Field

from pdrbf_pin import schema_docs
from pdrbf_pin.controllers import registry
from pdrbf_pin.errors import ConfigError
from pdrbf_pin.experiments import Experiment
from pdrbf_pin.field_meta import about

DOC = REPO / "docs" / "experiment-files.md"
STEP = REPO / "experiments" / "paper" / "step.toml"


def experiment_files() -> list[Path]:
    """Every experiment file shipped (perturbation spec files have no controllers)."""
    paths = sorted(glob.glob(str(REPO / "experiments" / "**" / "*.toml"), recursive=True))
    return [Path(p) for p in paths if "controllers" in tomllib.loads(Path(p).read_text())]


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = schema_docs.experiment_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_experiment_files_doc_is_current():
    assert DOC.read_text(encoding="utf-8") == schema_docs.experiment_files_markdown(), (
        "docs/experiment-files.md is stale: run `make docs-schema` "
        "(pdrbf schema --markdown --out docs/experiment-files.md)"
    )


def test_every_numeric_field_has_a_unit():
    assert schema_docs.missing_units() == [], (
        "give these fields a unit in their metadata: Annotated[float, about(..., unit=...)]"
    )


def test_every_field_has_an_example_or_a_default():
    assert schema_docs.missing_examples() == [], "add an example to schema_docs.EXAMPLES"


def test_every_table_and_controller_type_is_documented():
    text = schema_docs.experiment_files_markdown()
    for header in ("[plant]", "[nominal]", "[initial]", "[actuators]", "[sensing]"):
        assert f"`{header}`" in text
    for kind in ('kind "step"', 'kind "sinusoid"', 'kind "none"'):
        assert kind in text
    for name in registry.names():
        assert f'"{name}"' in text, name
    assert "| `kp` | list of numbers or number | N·m/rad |" in text
    assert "| `duration` | number | s | *required* | `15.0` |" in text


def minimal() -> dict:
    return {
        "name": "x",
        "duration": 1.0,
        "plant": {"urdf": "arm.urdf"},
        "nominal": {"urdf": "arm.urdf"},
        "reference": {"kind": "step", "amplitude": [0.5, 0.3], "step_time": [0.0, 0.5]},
        "controllers": {"pdg": {}},
    }


def test_the_examples_are_valid_experiment_tables(validator):
    """Each example table of the reference, put in a minimal file, is accepted by the
    experiment loader and by the JSON Schema."""
    for key, tables in schema_docs.EXAMPLES.items():
        for table in tables:
            raw = minimal()
            if key == "":
                raw.update(table)
            elif key.startswith("controllers."):
                raw["controllers"] = {"c": copy.deepcopy(table)}
            elif key.startswith("events."):  # an array of tables
                raw["events"] = [copy.deepcopy(table)]
            else:
                raw[key.split(".")[0]] = copy.deepcopy(table)
            Experiment.from_dict(raw)  # raises on an invalid example
            assert list(validator.iter_errors(raw)) == [], (key, table)


def test_shipped_experiment_files_validate_against_the_json_schema(validator):
    files = experiment_files()
    assert len(files) >= 5
    for path in files:
        errors = [
            error.message for error in validator.iter_errors(tomllib.loads(path.read_text()))
        ]
        assert errors == [], (path, errors)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda raw: raw.update(durration=1.0), "'durration' was unexpected"),
        (lambda raw: raw["controllers"]["pdg"].update(kpp=1.0), "'kpp' was unexpected"),
        (lambda raw: raw["plant"].update(robot="ur5"), "is valid under each of"),
        (lambda raw: raw.update(integrator="rk5"), "'rk5' is not one of"),
        (lambda raw: raw["controllers"].update(mine={"kp": 1.0}), "not valid under any"),
        (lambda raw: raw.pop("duration"), "'duration' is a required property"),
    ],
)
def test_the_json_schema_rejects_what_the_loader_rejects(validator, change, message):
    raw = tomllib.loads(STEP.read_text())
    change(raw)
    errors = [error.message for error in validator.iter_errors(raw)]
    assert any(message in error for error in errors), errors
    with pytest.raises(ConfigError, match=r"\S"):  # the loader agrees
        Experiment.from_dict(raw, base=STEP.parent)


def test_the_json_schema_carries_units_and_untyped_tables(validator):
    schema = schema_docs.experiment_schema()
    assert schema["$schema"].endswith("2020-12/schema")
    duration = schema["properties"]["duration"]
    assert (duration["unit"], duration["description"]) == ("s", "length of the run")
    pd = schema["$defs"]["PDConfigUntyped"]["properties"]["kp"]
    assert pd["unit"] == "N·m/rad"
    assert pd["description"].startswith("K_p")
    # default_factory defaults are in the schema too (the reference shows every default)
    assert schema["$defs"]["RBFNNConfig"]["properties"]["centres"]["default"][0][0] == 1.0
    raw = minimal()
    raw["controllers"] = {"pdg_rbfnn": {"alpha": 0.02}, "custom": {"class": "m.py:C", "k": 1}}
    assert list(validator.iter_errors(raw)) == []


class _Sample(BaseModel):
    """Metadata in each form a field may carry it."""

    plain: Annotated[float, about("a speed", unit="m/s")] = 1.0
    pydantic_only: float = Field(2.0, description="a mass", json_schema_extra={"unit": "kg"})
    spread: Annotated[list[float], about(unit="rad")] = [1.0, 2.0]
    mode: Annotated[Literal["a", "b"], about("a string")] = "a"
    nothing: int = 0


def test_field_metadata_is_the_json_schemas():
    properties = _Sample.model_json_schema()["properties"]
    described = {
        name: (node.get("unit"), node.get("description")) for name, node in properties.items()
    }
    assert described == {
        "plain": ("m/s", "a speed"),
        "pydantic_only": ("kg", "a mass"),
        "spread": ("rad", None),
        "mode": (None, "a string"),
        "nothing": (None, None),
    }


class _Bare(registry.ControllerSettings):
    type: Literal["bare"]
    gain: float = 2.5
    gains: list[float] | float | None = None
    label: str


def test_a_user_type_without_metadata_is_documented_by_type_and_default():
    registry.register("bare", _Bare, lambda config, nominal, context: None)
    try:
        schema = schema_docs.experiment_schema()
        (section,) = [
            section
            for section in schema_docs.sections(schema, builtin_only=False)
            if section.key == "controllers._Bare"
        ]
        docs = {doc.key: doc for doc in schema_docs.field_docs(schema, section)}
        assert [docs[key].type for key in ("gain", "gains", "label")] == [
            "number",
            "list of numbers or number",
            "string",
        ]
        assert [docs[key].default for key in ("type", "gain", "gains", "label")] == [
            "the table's NAME",
            "`2.5`",
            "unset",
            "*required*",
        ]
        assert docs["gain"].unit == "?"  # unknown, and said so
        assert docs["gain"].description == ""
        assert docs["type"].description == "the controller type (default: the table's key)"
        text = schema_docs.experiment_files_markdown(builtin_only=False)
        assert "| `gain` | number | ? | `2.5` | `2.5` |  |" in text
        assert schema_docs.missing_units(builtin_only=False) == ["_Bare.gain", "_Bare.gains"]
        assert schema_docs.missing_units() == []  # the built-in tables: complete
    finally:
        registry.unregister("bare")


def test_pdrbf_schema_prints_the_schema_and_the_reference(tmp_path):
    result = pdrbf("schema")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == json.loads(schema_docs.schema_json())
    out = tmp_path / "experiment-files.md"
    result = pdrbf("schema", "--markdown", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_text(encoding="utf-8") == DOC.read_text(encoding="utf-8")
    again = pdrbf("schema", "--markdown", "--out", str(out))  # its own file: replaced
    assert again.returncode == 0, again.stderr
    schema = tmp_path / "experiment.schema.json"
    for _ in range(2):  # written, then replaced (it carries the generated-file signature)
        result = pdrbf("schema", "--out", str(schema))
        assert result.returncode == 0, result.stderr
    assert json.loads(schema.read_text())["title"] == "pdrbf experiment file"
    foreign = tmp_path / "notes.md"
    foreign.write_text("mine\n")
    refused = pdrbf("schema", "--markdown", "--out", str(foreign))
    assert refused.returncode == 2
    assert len(refused.stderr.strip().splitlines()) == 1
    assert foreign.read_text() == "mine\n"


def _hooks():
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_hooks", REPO / "docs" / "_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_docs_build_reads_the_projects_docstring_conventions():
    hooks = _hooks()
    text = "Run.\n\nArgs:\n    q, v: Positions and\n        velocities.\n    x: Other.\n\nReturns:\n    a, b: kept\n"
    assert hooks.split_grouped_entries(text).splitlines() == [
        "Run.",
        "",
        "Args:",
        "    q: Positions and",
        "        velocities.",
        "    v: Positions and",
        "        velocities.",
        "    x: Other.",
        "",
        "Returns:",
        "    a, b: kept",
    ]
    assert (
        hooks.sphinx_to_markdown(":class:`~a.b.C`, :func:`a.f`, :mod:`.x`") == "`C`, `a.f`, `.x`"
    )
    nav = [{"Home": "index.md"}, {"Controllers": "controllers.md"}, {"API": [{"E": "e.md"}]}]
    assert hooks._prune(nav, str(REPO / "nowhere")) == [
        {"Home": "index.md"},
        {"API": [{"E": "e.md"}]},
    ]
