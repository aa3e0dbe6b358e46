"""The README's "## Python API" section runs as written.

Its ```python blocks run in order in one namespace, as a user pastes them into a session,
from a scratch folder that holds the repository's ``experiments/`` and ``urdf/`` (links), so
that the relative paths of the README resolve and what the blocks write stays there. A block
preceded by an HTML comment starting ``<!-- not run`` (the viewer, which serves a page) is
compiled and its imports are executed, nothing more. Tracebacks name README.md's lines.
"""

from __future__ import annotations

import ast
import contextlib
import io
import json
import re

import matplotlib
import pytest
from conftest import REPO

matplotlib.use("Agg")

import matplotlib.pyplot as plt

README = REPO / "README.md"
SECTION = "## Python API"
BLOCK = re.compile(
    r"(?P<comment><!--[^\n]*-->\n)?```python\n(?P<code>.*?)^```$", re.DOTALL | re.MULTILINE
)


def api_blocks() -> list[tuple[int, str, bool]]:
    """(README line of the block's first code line, code, whether it is run) per block."""
    text = README.read_text(encoding="utf-8")
    start = text.index(f"\n{SECTION}\n") + 1
    end = text.find("\n## ", start)
    section = text[start : len(text) if end < 0 else end]
    first_line = text[:start].count("\n") + 1
    blocks = []
    for match in BLOCK.finditer(section):
        line = first_line + section[: match.start("code")].count("\n")
        comment = match.group("comment") or ""
        blocks.append((line, match.group("code"), not comment.startswith("<!-- not run")))
    return blocks


def compiled(line: int, code: str, source: str = "exec") -> object:
    # Padded so that a traceback's line numbers are README.md's.
    return compile("\n" * (line - 1) + code, str(README), source)


def test_the_section_has_the_high_and_low_level_routes():
    blocks = api_blocks()
    assert len(blocks) >= 3
    code = "\n".join(code for _, code, _ in blocks)
    for name in ("Experiment.load(", ".with_overrides(", "run_experiment(", "save_run("):
        assert name in code
    for name in ("load_results(", ".plot()", ".to_pandas()", ".to_csv(", "simulate("):
        assert name in code
    assert code.index("Experiment.load(") < code.index("simulate(")
    assert [run for _, _, run in blocks].count(False) == 1  # only the viewer is not run


def test_the_python_api_blocks_run(tmp_path, monkeypatch):
    for name in ("experiments", "urdf"):
        (tmp_path / name).symlink_to(REPO / name, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__readme__"}
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            for line, code, run in api_blocks():
                if run:
                    exec(compiled(line, code), namespace)
                else:  # its imports must still resolve
                    tree = ast.parse("\n" * (line - 1) + code)
                    imports = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
                    compiled(line, code)
                    exec(compile(ast.Module(imports, []), str(README), "exec"), namespace)
    finally:
        plt.close("all")
    output = printed.getvalue()

    # What the high-level block says and writes.
    assert "pdg_rbfnn" in output
    metrics = json.loads((tmp_path / "results" / "step" / "metrics.json").read_text())
    assert metrics["duration"] == pytest.approx(8.0, abs=1e-12)
    assert set(metrics["controllers"]) == {"pdg", "pdg_rbfnn"}
    assert "8.0 ['pdg', 'pdg_rbfnn'] (8001, 2)" in output  # the comment in the README
    header = (tmp_path / "pdg_rbfnn.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t"
    assert {"q_1", "q_d_1", "tau_nn_1"} <= set(header)
    assert (tmp_path / "results" / "step" / "figures" / "tracking.png").stat().st_size > 0
    assert not (REPO / "pdg_rbfnn.csv").exists()

    # The low-level block's shapes are those its comment gives.
    assert "(3, 15001, 2) (15001, 2)" in output
    itae = re.findall(r"^\[(.*)\]$", output, re.MULTILINE)[-1].split(", ")
    assert len(itae) == 3
    assert all(0.0 < float(value) < 10.0 for value in itae)
