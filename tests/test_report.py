"""The reproduction report stands alone: every name, index and equation it uses is defined on
the page, the page links nowhere else, and its numbers are computed (a short reproduction)."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import pytest
from conftest import REPO, pdrbf

from pdrbf_pin.reproduction import (
    TESTS,
    Comparison,
    fit_residual,
    fit_summary,
    reproduce,
    step_residual,
)

PAPER = REPO / "experiments" / "paper"
#: Link 1's mass of the fixture's Table 7 plant [kg] (the paper's is 1.2): the report must
#: show what the runs used, and call the plant heavier only because it is.
HEAVY_LINK1 = 1.5


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """The paper's four tests shortened to 5.5 s (joint 2 still steps at 5 s), on a Table 7
    plant made heavier; no round-off ensembles, no sensitivity study: seconds."""
    root = tmp_path_factory.mktemp("short")
    folder = root / "paper"
    folder.mkdir()
    urdf = (REPO / "urdf" / "arm2dof.urdf").resolve()
    table7 = (REPO / "urdf" / "arm2dof_table7.urdf").read_text()
    heavy = root / "arm2dof_table7.urdf"
    assert table7.count('<mass value="1.2"/>') == 1
    heavy.write_text(table7.replace('<mass value="1.2"/>', f'<mass value="{HEAVY_LINK1}"/>'))
    for test in TESTS:
        text = (PAPER / f"{test}.toml").read_text()
        text = text.replace('"../../urdf/arm2dof.urdf"', f'"{urdf}"')
        text = text.replace('"../../urdf/arm2dof_table7.urdf"', f'"{heavy}"')
        text = re.sub(r"(?m)^duration = .*$", "duration = 5.5", text)
        (folder / f"{test}.toml").write_text(text)
    result = reproduce(root / "out", experiments_dir=folder, sensitivity=False, roundoff=0, jobs=1)
    return result, folder


def _section(report: str, heading: str) -> str:
    start = report.index(heading)
    end = report.find("\n## ", start + 1)
    return report[start : end if end >= 0 else None]


def _tables(report: str) -> list[list[list[str]]]:
    """Every Markdown table of ``report``: rows of cells, the header first (rule dropped)."""
    tables: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*report.splitlines(), ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if not all(re.fullmatch(r":?-+:?", cell) for cell in cells):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def _name(quantity: str) -> str:
    """``"θ1 settling time [s]"`` → ``"settling time"``; ``"ITAE"`` → ``"ITAE"``."""
    return re.sub(r"^θ\d+ ", "", re.sub(r" \[[^\]]+\]$", "", quantity))


def test_every_name_and_index_of_a_table_is_in_the_glossary(short):
    result, _ = short
    report = (result.out_dir / "report.md").read_text()
    glossary = _section(report, "## Glossary")
    assert report.index("## Glossary") < report.index("## Summary")
    controllers: set[str] = set()
    quantities: set[str] = set()
    for table in _tables(report):
        header, rows = table[0], table[1:]
        for column, title in enumerate(header):
            cells = {row[column] for row in rows if column < len(row)}
            if title == "controller":
                controllers |= cells
            elif title in ("quantity", "index"):
                quantities |= {_name(cell) for cell in cells}
    assert controllers == {"PD+G", "PD+G+RBFNN (proposed)"}
    assert {"ITAE", "ISE", "IAE", "RMSE", "settling time", "overshoot"} <= quantities
    for name in controllers | quantities:
        assert f"**{name}**" in glossary, name
    # Each controller with its law, each index with its definition and its unit.
    assert "**PD+G+RBFNN (proposed)** (`pdg_rbfnn`" in glossary
    assert "τ = K_p e + K_d ė + Ĝ(q) **(7)**" in glossary
    for index, unit in (("ITAE", "rad·s²"), ("ISE", "rad²·s"), ("IAE", "rad·s"), ("RMSE", "rad")):
        line = next(line for line in glossary.splitlines() if line.startswith(f"- **{index}**"))
        assert line.endswith(f"[{unit}], summed over the joints.") or line.endswith(f"[{unit}].")
    assert "- **ITAE** = Σ_j ∫₀ᵀ t |e_j(t)| dt [rad·s²], summed over the joints." in glossary
    # Terms are defined before they are used: "variant" first appears in the glossary.
    assert report.index("variant") > report.index("## Glossary")
    assert "*variant*" in glossary


def test_every_cited_equation_is_shown(short):
    result, _ = short
    report = (result.out_dir / "report.md").read_text()
    shown = {int(n) for n in re.findall(r"\*\*\((\d+)\)", report)}
    shown |= {int(n) for n in re.findall(r"\*\*\(\d+\)-\((\d+)\)\*\*", report)}
    cited = set()
    for first, last in re.findall(r"[Ee]qs?\. \(?(\d+)\)?(?:-\(?(\d+)\)?)?", report):
        cited |= set(range(int(first), int(last or first) + 1))
    assert {1, 2, 4, 12, 41, 42} <= cited
    assert cited <= shown, cited - shown


def test_the_parameters_shown_are_those_the_runs_used(short):
    result, _ = short
    report = (result.out_dir / "report.md").read_text()
    parameters = _section(report, "## Parameters used")
    m1 = next(line for line in parameters.splitlines() if line.startswith("| M1 |"))
    plant = result.setups["uncertainty"].plant
    assert plant.model.inertias[1].mass == HEAVY_LINK1
    assert m1.endswith(f"| 1 | {HEAVY_LINK1:g} |")
    assert "Table 7: `arm2dof_table7.urdf` (plant in uncertainty)" in parameters
    kp = result.setups["step"].controller("pdg").kp
    assert f"| PD+G | {', '.join(TESTS)} | [{kp[0]:g}, {kp[1]:g}] |" in parameters
    # The Table 8 diagnosis compares the masses it read: heavier here, as heavy in the paper's;
    # and, separately, the gravity moments where PD+G rests: heavier in all, this plant still
    # needs less gravity torque on θ2 than the model gives (link 2 is lighter, its COM nearer).
    table8 = _section(report, "## Table 8")
    total = 0.8 + HEAVY_LINK1
    assert f"is heavier than the model the controllers use ({total:g} kg against 2 kg)" in table8
    rest = re.search(r"θ1 (.+?), θ2 (.+?); G − Ĝ", table8)
    assert rest is not None
    assert rest.group(1) == "about the same (-0.73 %: Ĝ about matches G)"
    assert rest.group(2) == "36 % smaller (Ĝ over-compensates)"


def _numbers(text: str) -> list[float]:
    return [float(value) for value in text.split(", ")]


def test_table8_prints_the_mismatch_where_the_steady_error_solves_it(short):
    """The G − Ĝ printed is K_p times the e printed (to the 3 digits printed): both are taken
    at the rest q = q_d − e."""
    result, _ = short
    table8 = _section((result.out_dir / "report.md").read_text(), "## Table 8")
    error = re.search(r"\) gives e = \[([^\]]+)\] rad", table8)
    mismatch = re.search(r"G − Ĝ = \[([^\]]+)\] N·m = K_p e", table8)
    assert error is not None
    assert mismatch is not None
    kp = result.setups["uncertainty"].controller("pdg").kp
    for joint, (e, gap) in enumerate(
        zip(_numbers(error.group(1)), _numbers(mismatch.group(1)), strict=True)
    ):
        # Each printed to 3 digits: up to 0.5 % off apiece; at q_d they would differ by 8-11 %.
        assert kp[joint] * e == pytest.approx(gap, rel=1e-2), joint


def test_a_disturbance_after_the_run_is_not_diagnosed(short):
    """The fixture's runs end at 5.5 s, before the disturbance's onset (8 s): nothing is said
    of what it does (no "learnt within 0 s", no negative predicted ITAE)."""
    result, _ = short
    table6 = _section((result.out_dir / "report.md").read_text(), "## Table 6")
    assert "starts at t = 8 s, not before the run's end (5.5 s)" in table6
    assert "τ_NN" not in table6
    assert "pushes it toward the target" not in table6


def test_table9_is_compared_in_percentage_points(short):
    result, _ = short
    report = (result.out_dir / "report.md").read_text()
    table9 = _section(report, "## Table 9")
    assert "| test | index | paper [%] | reproduced [%] | difference [pp] | |" in table9
    lines = [line for line in table9.splitlines() if line.startswith("| ") and "[%]" not in line]
    assert len(lines) == len(result.improvements) == 16
    for line, row in zip(lines, result.improvements, strict=True):
        assert row.points
        assert row.absolute
        assert row.difference == pytest.approx(row.value - row.paper)
        assert line.split("|")[5].strip() == f"{row.value - row.paper:+.2f}"
    for number in (4, 5, 6, 8):
        assert "| controller | quantity | paper | reproduced | difference | |" in _section(
            report, f"## Table {number}"
        )


def test_published_values_near_zero_are_compared_absolutely():
    near = Comparison(4, "step", "pdg_rbfnn", "θ1 overshoot [%]", 0.07, 0.0)
    assert near.absolute
    assert near.relative_difference is None
    assert near.shown_difference == "-0.07 pp"
    assert near.flagged  # 0.07 pp > the stated 0.05 pp
    assert not Comparison(4, "step", "pdg", "θ1 overshoot [%]", 0.07, 0.1).flagged
    far = Comparison(4, "step", "pdg", "θ1 overshoot [%]", 4.14, 4.098)
    assert not far.absolute
    assert far.shown_difference == "-1.0 %"
    # An index near zero is still compared relatively: only percentages have a floor.
    small = Comparison(5, "sinusoid", "pdg_rbfnn", "ISE", 0.0003, 0.0004)
    assert not small.absolute
    assert small.flagged


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.href: list[str] = []
        self.src: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if values.get("href") is not None:
            self.href.append(str(values["href"]))
        if values.get("src") is not None:
            self.src.append(str(values["src"]))
        if values.get("id"):
            self.ids.add(str(values["id"]))


def test_report_html_has_no_link_leaving_the_page(short):
    result, _ = short
    page = (result.out_dir / "report.html").read_text()
    links = _Links()
    links.feed(page)
    assert links.href, "the page links to its glossary"
    assert all(href.startswith("#") for href in links.href), links.href
    assert {href[1:] for href in links.href} <= links.ids
    assert len(links.src) == 4
    assert all(src.startswith("data:image/png;base64,") for src in links.src)
    assert "README.md</a>" not in page
    assert '<h2 id="glossary">Glossary</h2>' in page


def test_the_report_and_fit_steps_print_the_same_step_fit(short, tmp_path):
    result, folder = short
    report = (result.out_dir / "report.md").read_text()
    section = _section(report, "## Step amplitudes")
    residual = fit_residual(result.runs["step"])
    assert fit_summary(residual) in section
    assert step_residual(result.setups["step"]) == residual  # one computation, one number
    cli = pdrbf("fit-steps", str(folder / "step.toml"), cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    line = next(line for line in cli.stdout.splitlines() if "file amplitude" in line)
    assert line.endswith(fit_summary(residual))
