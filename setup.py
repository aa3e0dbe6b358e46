"""Build of the optional compiled extension ``pdrbf_pin._native`` (the rest is pyproject.toml).

The extension is compiled against the Pinocchio headers and libraries that the ``pin`` wheel
ships under ``<site-packages>/cmeel.prefix`` (``pin`` and ``cmeel-eigen``, for Eigen's headers,
are build requirements in pyproject.toml), and finds them there at run time through its
rpath. It is optional: without a C++ compiler (or without those files) the install still
succeeds and ``pdrbf_pin.plant`` uses its numpy fallback (``pdrbf_pin.plant.native_status()``
says which). ``PDRBF_CMEEL_PREFIX`` may name the cmeel prefix to build against.

Never add ``-march=native``: it changes Eigen's alignment, hence the layout of
``pinocchio.Model`` that the extension reads from the wheel's Python objects.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import sysconfig
from pathlib import Path
from typing import Any

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup

CMEEL = "cmeel.prefix"

#: INTERFACE_COMPILE_DEFINITIONS of the ``pinocchio::pinocchio_default`` CMake target and of the
#: targets it brings (``pinocchio_headers``, ``coal::coal``), from the wheel's
#: lib/cmake/{pinocchio,coal}/*Targets.cmake. PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION makes the
#: algorithms resolve to the explicit instantiations compiled into libpinocchio_default.
DEFINES = [
    ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
    ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
    ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
    ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
    ("PINOCCHIO_WITH_COLLISION", None),
    ("COAL_BACKWARD_COMPATIBILITY_WITH_HPP_FCL", None),
    ("COAL_HAS_OCTOMAP", None),
    ("COAL_HAVE_OCTOMAP", None),
    ("OCTOMAP_MAJOR_VERSION", "1"),
    ("OCTOMAP_MINOR_VERSION", "10"),
    ("OCTOMAP_PATCH_VERSION", "0"),
]


def _note(message: str) -> None:
    print(f"pdrbf_pin._native: {message}", file=sys.stderr)


def cmeel_prefixes() -> list[Path]:
    """Existing cmeel prefixes of this build environment, in sys.path order (as ``cmeel``
    itself finds them), then the one of the importable ``pinocchio``.

    In pip's isolated build the build requirements' prefix comes first. (The target
    environment's cmeel.pth may still put that environment's Pinocchio on sys.path, hence
    the order: the exact ``pin`` of the build requirements wins.)
    """
    candidates: list[Path] = []
    if os.environ.get("PDRBF_CMEEL_PREFIX"):
        candidates.append(Path(os.environ["PDRBF_CMEEL_PREFIX"]))
    candidates += [Path(entry) / CMEEL for entry in sys.path if entry]
    spec = importlib.util.find_spec("pinocchio")
    if spec is not None and spec.origin:
        candidates += [p for p in Path(spec.origin).resolve().parents if p.name == CMEEL][:1]
    found: list[Path] = []
    for candidate in candidates:
        resolved = candidate.resolve()
        if resolved.is_dir() and resolved not in found:
            found.append(resolved)
    return found


def native_extension() -> Pybind11Extension | None:
    prefixes = cmeel_prefixes()
    pinocchio = next(
        (
            p
            for p in prefixes
            if (p / "include" / "pinocchio" / "config.hpp").is_file()
            and (p / "lib" / "libpinocchio_default.so").exists()
        ),
        None,
    )
    eigen = next(
        (p / "include/eigen3" for p in prefixes if (p / "include/eigen3/Eigen/Core").is_file()),
        None,
    )
    if pinocchio is None or eigen is None:
        missing = "Pinocchio (the pin wheel)" if pinocchio is None else "Eigen (cmeel-eigen)"
        _note(f"not built: no {missing} headers in {[str(p) for p in prefixes]}")
        return None
    boost_python = f"boost_python{sys.version_info.major}{sys.version_info.minor}"
    _note(f"building against {pinocchio} and Eigen in {eigen}")
    return Pybind11Extension(
        "pdrbf_pin._native",
        ["pdrbf_pin/_native.cpp"],
        cxx_std=17,
        include_dirs=[str(pinocchio / "include"), str(eigen)],
        library_dirs=[str(pinocchio / "lib")],
        libraries=["pinocchio_default", boost_python],
        define_macros=DEFINES,
        # Element-wise arithmetic exactly as written (no FMA contraction), as numpy does it.
        extra_compile_args=["-ffp-contract=off", "-Wno-deprecated-declarations"],
        # Installed: pdrbf_pin/ sits next to cmeel.prefix/ in site-packages.
        extra_link_args=["-Wl,-rpath,$ORIGIN/../" + CMEEL + "/lib"],
        optional=True,
    )


class BuildExt(build_ext):
    """Always rebuilds (never reuses a leftover object). An editable install leaves the
    extension in the source tree: also point its rpath at the target environment's cmeel
    prefix (pip builds in an isolated environment, but with the target's interpreter, so
    sysconfig names the target's site-packages)."""

    def initialize_options(self) -> None:
        super().initialize_options()
        # Always compile: a stale object in a leftover build/ folder (say, from before the
        # compiler was removed, or for another Pinocchio) must never be installed silently.
        self.force = True

    def build_extension(self, ext: Any) -> None:
        if self.inplace or getattr(self, "editable_mode", False):
            target = Path(sysconfig.get_paths()["platlib"]) / CMEEL / "lib"
            ext.extra_link_args = [*ext.extra_link_args, f"-Wl,-rpath,{target}"]
        super().build_extension(ext)


extension = native_extension()
setup(
    ext_modules=[extension] if extension is not None else [],
    cmdclass={"build_ext": BuildExt},
)
