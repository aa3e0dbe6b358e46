"""A user's URDF with ``package://`` meshes: ``plant.package_dirs`` in the experiment file and
``view --package-dir`` resolve them; a mesh that cannot be found is one line naming the kind
of geometry and the folders searched."""

from __future__ import annotations

import pytest
from conftest import PAPER_URDF, pdrbf

#: A tetrahedron, as an ASCII STL [m].
TETRAHEDRON = """solid tet
facet normal 0 0 -1
 outer loop
  vertex 0 0 0
  vertex 0.1 0 0
  vertex 0 0.1 0
 endloop
endfacet
facet normal 0 -1 0
 outer loop
  vertex 0 0 0
  vertex 0 0 0.1
  vertex 0.1 0 0
 endloop
endfacet
facet normal -1 0 0
 outer loop
  vertex 0 0 0
  vertex 0 0.1 0
  vertex 0 0 0.1
 endloop
endfacet
facet normal 1 1 1
 outer loop
  vertex 0.1 0 0
  vertex 0 0 0.1
  vertex 0 0.1 0
 endloop
endfacet
endsolid tet
"""

MESHES = """    <visual>
      <geometry><mesh filename="package://mypkg/meshes/tet.stl"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://mypkg/meshes/tet.stl"/></geometry>
    </collision>
"""

EXPERIMENT = """
name = "meshes"
duration = 0.2
[plant]
urdf = "arm.urdf"
{package_dirs}
[nominal]
urdf = "arm.urdf"
[reference]
kind = "step"
amplitude = [0.5, 0.3]
step_time = [0.0, 0.1]
[controllers.pdg]
kp = [49.8072, 18.4379]
kd = [16.0914, 19.6671]
"""


@pytest.fixture
def study(tmp_path):
    mesh = tmp_path / "packages" / "mypkg" / "meshes" / "tet.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_text(TETRAHEDRON)
    folder = tmp_path / "study"
    folder.mkdir()
    urdf = PAPER_URDF.read_text().replace(
        '  <link name="link1">\n', '  <link name="link1">\n' + MESHES, 1
    )
    assert "package://mypkg" in urdf
    (folder / "arm.urdf").write_text(urdf)
    return folder


def run(study, tmp_path, package_dirs: str = "") -> str:
    (study / "mine.toml").write_text(EXPERIMENT.format(package_dirs=package_dirs))
    done = pdrbf("run", str(study / "mine.toml"), "--out", "r", "--no-figures", "--force",
                 cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return str(tmp_path / "r")


@pytest.mark.parametrize("geometry", ["visual", "collision"])
def test_an_unresolved_mesh_names_the_geometry_and_the_folders(study, tmp_path, geometry):
    results = run(study, tmp_path)
    page = pdrbf("view", results, "--html", "page.html", "--geometry", geometry, cwd=tmp_path)
    assert page.returncode == 2
    (line,) = page.stderr.strip().splitlines()
    assert f"cannot load the {geometry} meshes (" in line
    assert f"package folders searched: {study}" in line
    assert "--package-dir" in line
    assert not (tmp_path / "page.html").exists()


def test_package_dir_on_the_command_line(study, tmp_path):
    results = run(study, tmp_path)
    page = pdrbf(
        "view", results, "--html", "page.html", "--package-dir", str(tmp_path / "packages"),
        cwd=tmp_path,
    )  # fmt: skip
    assert page.returncode == 0, page.stderr
    assert (tmp_path / "page.html").stat().st_size > 1000


def test_package_dirs_in_the_experiment_file(study, tmp_path):
    results = run(study, tmp_path, 'package_dirs = ["../packages"]')
    page = pdrbf("view", results, "--html", "page.html", "--geometry", "collision", cwd=tmp_path)
    assert page.returncode == 0, page.stderr
    named = pdrbf(
        "run", str(study / "mine.toml"), "--set", "plant.robot=ur5", "--set", "nominal.robot=ur5",
        "--out", "u", cwd=tmp_path,
    )  # fmt: skip
    assert named.returncode == 2
    assert "package_dirs apply to a URDF file" in named.stderr
