"""The notebooks (jupytext .py files) run from start to end, as a user would run them."""

from __future__ import annotations

import runpy

import pytest
from conftest import REPO

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.py"))


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_runs(path, monkeypatch):
    monkeypatch.chdir(REPO)
    runpy.run_path(str(path), run_name="__main__")
