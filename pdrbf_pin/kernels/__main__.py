"""Build the generated kernels ahead of their first use: ``python -m pdrbf_pin.kernels
[ROBOT | URDF ...]`` builds the tracer (once per Pinocchio, CasADi and compiler release) and
the kernels of each arm named (an example-robot-data name of ``pdrbf robots`` or a URDF
path) into the cache (``PDRBF_KERNEL_CACHE``, else the user's cache folder).

``make`` runs it at install for the arms the test suite uses, so that the suite does not
pay for the tracer's compilation. Exit 0 when everything was built (or already cached), 1
when the kernels cannot be built here (no compiler, no CasADi: the numeric path serves), 2
for an unknown arm.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import PdrbfError
from ..model import ArmModel
from . import build, load


def main(arguments: list[str]) -> int:
    def say(line: str) -> None:
        print(f"pdrbf-kernels: {line}", file=sys.stderr, flush=True)

    try:
        toolchain = build.find_toolchain()
        build.tracer(toolchain, build.versions(), say)
    except build.BuildFailure as failure:
        say(f"no generated kernels here, the numeric path serves: {failure}")
        return 1
    for name in arguments:
        try:
            arm = ArmModel.from_urdf(name) if Path(name).suffix == ".urdf" else None
            arm = arm or ArmModel.from_robot(name)
        except PdrbfError as exc:
            say(f"error: {exc}")
            return 2
        kernels = load(arm.model, progress=say)
        if kernels.path != "generated":
            say(f"{name}: the numeric path serves: {kernels.reason}")
            return 1
        say(f"{name}: {kernels.path} ({build.cache_root()})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
