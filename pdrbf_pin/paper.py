"""The paper's published numbers, as data, each cited by table.

These values appear in reports only in "paper" columns, next to what the toolkit computes.
Source: "Adaptive PD-Based Control of Robot Manipulators with Gravity Compensation and RBF
Neural Networks", Section 4, Tables 4, 5, 6, 8 and 9.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

INDICES = ("itae", "ise", "iae", "rmse")


@dataclass(frozen=True)
class PaperTable:
    """One results table of the paper.

    Attributes:
        number: Table number in the paper.
        experiment: Name of the experiment file (``experiments/paper/NAME.toml``) it reports.
        caption: The paper's caption.
        aggregate: Controller → index → published value (one number per controller).
        joints: Controller → per-joint (settling time [s], overshoot [%]), Table 4 only.
    """

    number: int
    experiment: str
    caption: str
    aggregate: Mapping[str, Mapping[str, float]]
    joints: Mapping[str, tuple[tuple[float, float], ...]] = field(
        default_factory=lambda: MappingProxyType({})
    )


def _frozen(table: dict[str, dict[str, float]]) -> Mapping[str, Mapping[str, float]]:
    return MappingProxyType({key: MappingProxyType(value) for key, value in table.items()})


TABLE4 = PaperTable(
    4,
    "step",
    "Performance comparison for step trajectory tracking.",
    _frozen(
        {
            "pdg": {"itae": 2.038, "ise": 0.108, "iae": 0.534, "rmse": 0.085},
            "pdg_rbfnn": {"itae": 1.963, "ise": 0.094, "iae": 0.4745, "rmse": 0.079},
        }
    ),
    MappingProxyType(
        {"pdg": ((1.382, 4.14), (4.125, 0.00)), "pdg_rbfnn": ((0.822, 0.07), (4.168, 0.00))}
    ),
)
TABLE5 = PaperTable(
    5,
    "sinusoid",
    "Performance comparison for sinusoidal trajectory tracking.",
    _frozen(
        {
            "pdg": {"itae": 5.06, "ise": 0.0096, "iae": 0.531, "rmse": 0.022},
            "pdg_rbfnn": {"itae": 0.35, "ise": 0.0003, "iae": 0.049, "rmse": 0.004},
        }
    ),
)
TABLE6 = PaperTable(
    6,
    "disturbance",
    "Performance comparison for disturbance rejection test.",
    _frozen(
        {
            "pdg": {"itae": 52.47, "ise": 1.109, "iae": 4.46, "rmse": 0.236},
            "pdg_rbfnn": {"itae": 27.04, "ise": 0.724, "iae": 2.698, "rmse": 0.190},
        }
    ),
)
TABLE8 = PaperTable(
    8,
    "uncertainty",
    "Performance comparison for model uncertainty test.",
    _frozen(
        {
            "pdg": {"itae": 41.74, "ise": 0.885, "iae": 3.939, "rmse": 0.210},
            "pdg_rbfnn": {"itae": 27.05, "ise": 0.701, "iae": 2.684, "rmse": 0.188},
        }
    ),
)
#: Table 9: % improvement of the proposed controller over PD+G, per test.
TABLE9: Mapping[str, Mapping[str, float]] = _frozen(
    {
        "step": {"itae": 3.68, "ise": 12.96, "iae": 11.14, "rmse": 7.06},
        "sinusoid": {"itae": 93.08, "ise": 96.88, "iae": 90.77, "rmse": 81.82},
        "disturbance": {"itae": 48.47, "ise": 34.70, "iae": 39.50, "rmse": 19.49},
        "uncertainty": {"itae": 35.19, "ise": 20.79, "iae": 31.86, "rmse": 10.48},
    }
)

RESULT_TABLES: tuple[PaperTable, ...] = (TABLE4, TABLE5, TABLE6, TABLE8)
#: Figure number of each test's tracking plot.
FIGURES: Mapping[str, int] = MappingProxyType(
    {"step": 5, "sinusoid": 6, "disturbance": 7, "uncertainty": 8}
)
