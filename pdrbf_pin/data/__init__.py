"""Files the commands need, shipped inside the package (so a wheel install has them too).

``pdrbf_pin/data/urdf/`` holds the paper's arm (``arm2dof.urdf``, Table 1) and its Table 7
variant; ``pdrbf_pin/data/experiments/paper/`` the paper's four experiment files. They are
the only copies: the repository's ``urdf`` and ``experiments/paper`` are symbolic links to
these folders, so the relative paths inside the experiment files (``../../urdf/…``) resolve
the same way in a checkout and in an installed package.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def data_path(*parts: str) -> Path:
    """The path of a shipped file or folder, e.g. ``data_path("urdf", "arm2dof.urdf")``."""
    # The package is always installed unpacked (it has a compiled extension), so the
    # resource is a real file of the file system.
    return Path(str(files(__name__).joinpath(*parts)))


def paper_urdf() -> Path:
    """The paper's 2-DOF arm (Table 1): the default of ``--urdf``."""
    return data_path("urdf", "arm2dof.urdf")


def paper_experiments_dir() -> Path:
    """The folder of the paper's four experiment files (``step.toml`` … ``uncertainty.toml``)."""
    return data_path("experiments", "paper")
