"""The notebooks run from start to end as a user runs them: as notebooks.

Each jupytext ``.py`` file of ``notebooks/`` is read by jupytext into a notebook (nbformat),
then executed cell by cell by nbclient in a Jupyter kernel, with the repository root as the
kernel's working directory. The kernel is ``python3``, ipykernel's kernelspec that its wheel
installs under ``sys.prefix`` (``share/jupyter/kernels/python3``, no install step): its
``python`` is this interpreter, which a cell appended to each notebook checks. The packages
(``jupytext``, ``nbformat``, ``nbclient``, ``ipykernel``) are in the ``dev`` extra.
"""

from __future__ import annotations

import socket
import sys
import time

import jupytext
import nbclient
import nbformat
import pytest
from conftest import REPO
from jupyter_client.kernelspec import KernelSpecManager

from pdrbf_pin.viewer import DEFAULT_PORT

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.py"))
#: Seconds one cell may run (each notebook takes a few seconds in all).
CELL_TIMEOUT = 300
#: Seconds the kernel may take to start.
STARTUP_TIMEOUT = 120
#: Appended to each notebook: the kernel runs this interpreter, in the repository root.
CHECK_CELL = "import os, sys\nprint(sys.prefix)\nprint(os.getcwd())"


def test_there_are_notebooks():
    assert NOTEBOOKS


def test_notebooks_are_percent_format_with_code():
    for path in NOTEBOOKS:
        notebook = jupytext.read(path)
        assert notebook.metadata["jupytext"]["text_representation"]["format_name"] == "percent"
        assert any(cell.cell_type == "code" for cell in notebook.cells), path.name
        assert any(cell.cell_type == "markdown" for cell in notebook.cells), path.name


def test_python3_kernel_is_this_environment():
    spec = KernelSpecManager().get_kernel_spec("python3")
    # jupyter_client starts "python" (or python3, python3.X) as sys.executable.
    assert spec.argv[0] in {"python", "python3", sys.executable}, (spec.resource_dir, spec.argv)
    assert spec.language == "python"


@pytest.fixture
def busy_default_port():
    """The viewer's default port held by a listener of this process, as when a second
    kernel or ``pdrbf view`` already serves there: a notebook must not need that port.
    ``None`` when another process holds it now (it may let it go at any moment)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        # As the viewer probes: a port left in TIME_WAIT by an earlier server is free.
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            holder.bind(("127.0.0.1", DEFAULT_PORT))
        except OSError:
            yield None
            return
        holder.listen()
        yield DEFAULT_PORT


def stream_text(cell: nbformat.NotebookNode) -> str:
    return "".join(out.get("text", "") for out in cell.outputs if out.output_type == "stream")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_runs(path, busy_default_port, tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the kernel's tempfile files go here
    notebook = jupytext.read(path)
    notebook.cells.append(nbformat.v4.new_code_cell(CHECK_CELL))
    client = nbclient.NotebookClient(
        notebook,
        kernel_name="python3",
        timeout=CELL_TIMEOUT,
        startup_timeout=STARTUP_TIMEOUT,
        resources={"metadata": {"path": str(REPO)}},
    )
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError, with the cell's traceback, on a failure
    elapsed = time.perf_counter() - start
    print(f"{path.name}: {elapsed:.1f} s as a notebook (kernel start included)")  # pytest -s
    nbformat.validate(notebook)
    assert stream_text(notebook.cells[-1]).splitlines() == [sys.prefix, str(REPO)]
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert all(cell.execution_count is not None for cell in code)
    assert not [out for cell in code for out in cell.outputs if out.output_type == "error"]
    printed = "".join(stream_text(cell) for cell in code)
    if "viewer.url" in "".join(cell.source for cell in code):
        assert "http://127.0.0.1:" in printed
        if busy_default_port is not None:
            assert f":{busy_default_port}/" not in printed
