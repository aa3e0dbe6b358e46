"""Figures a reader can read alone: display names in legends inside the axes, the effort
limit on every joint that has one, titles of at most two lines that fit the figure."""

from __future__ import annotations

import numpy as np
import pytest

from pdrbf_pin.names import LABELS, label
from pdrbf_pin.plots import (
    EFFORT_LIMIT_GID,
    TITLE_LINES,
    histogram_figure,
    line_figure,
    set_titles,
    torque_figure,
    tracking_figure,
)
from pdrbf_pin.simulation import RunResult

#: The controller keys of the baseline study (experiments/baselines/*.toml), the Monte Carlo
#: improvement figure's series when it is run on one of them.
BASELINE_KEYS = ("pdg", "pdg_rbfnn", "pidg", "adaptive_gravity", "slotine_li", "ctc")


def fake_run(n: int = 2, samples: int = 201, *, peak: float = 1.0, **kwargs) -> RunResult:
    """A run of ``n`` joints whose torque on joint j swings ±``peak``·(j + 1) [N·m]."""
    t = np.linspace(0.0, 2.0, samples)
    q_d = np.column_stack([np.sin(t + j) for j in range(n)])
    tau = np.column_stack([peak * (j + 1) * np.sin(3 * t) for j in range(n)])
    zeros = np.zeros_like(q_d)
    return RunResult(t, 0.9 * q_d, zeros, q_d, zeros, zeros, tau, zeros.copy(), **kwargs)


def rendered(figure):
    """``figure`` laid out (constrained layout applied) without drawing pixels."""
    figure.draw_without_rendering()
    return figure


def inside(inner, outer, slack: float = 1.0) -> bool:
    """Whether the display box ``inner`` lies within ``outer`` (``slack`` pixels)."""
    return (
        inner.x0 >= outer.x0 - slack
        and inner.y0 >= outer.y0 - slack
        and inner.x1 <= outer.x1 + slack
        and inner.y1 <= outer.y1 + slack
    )


def title_fits(figure) -> None:
    """At most :data:`TITLE_LINES` lines, each within the figure's width."""
    title = figure._suptitle
    if title is None:
        return
    assert title.get_text().count("\n") + 1 <= TITLE_LINES, title.get_text()
    box = title.get_window_extent()
    assert inside(box, figure.bbox), (box, figure.bbox)


def built_in_types() -> list[str]:
    """The types the toolkit registers itself (not those other tests may add)."""
    import importlib

    from pdrbf_pin.controllers.registry import BUILTIN_MODULES

    return [
        entry.name
        for module in BUILTIN_MODULES
        for entry in importlib.import_module(f"pdrbf_pin.controllers.{module}").CONTROLLER_TYPES
    ]


def test_every_built_in_controller_type_has_a_display_name():
    types = built_in_types()
    assert "slotine_li" in types
    missing = [name for name in types if name not in LABELS and name != "custom"]
    assert missing == []
    assert len(set(LABELS.values())) == len(LABELS)  # no two types shown alike


def test_monte_carlo_legend_is_inside_its_axes_in_display_names():
    rng = np.random.default_rng(0)
    series = {name: rng.normal(50.0, 20.0, 64) for name in BASELINE_KEYS[1:]}
    figure = rendered(histogram_figure(series, xlabel="ITAE improvement over PD+G [%]"))
    axis = figure.axes[0]
    assert figure.legends == []  # none outside, on the figure
    legend = axis.get_legend()
    assert legend is not None
    assert inside(legend.get_window_extent(), axis.get_window_extent())
    texts = [text.get_text() for text in legend.get_texts()]
    entries = [text.split(":")[0] for text in texts if not text.startswith(("median", "0 "))]
    assert entries == [label(name) for name in BASELINE_KEYS[1:]]
    assert not any(
        key in text for key in ("pidg", "slotine_li", "adaptive_gravity", "ctc") for text in texts
    )


def test_monte_carlo_legend_covers_no_bar():
    rng = np.random.default_rng(1)
    series = {name: rng.normal(90.0, 3.0, 200) for name in ("pdg_rbfnn", "slotine_li")}
    figure = rendered(histogram_figure(series, xlabel="[%]"))
    axis = figure.axes[0]
    legend = axis.get_legend().get_window_extent()
    to_display = axis.transData.transform
    for patch in axis.patches:
        x, y, width, height = patch.get_x(), patch.get_y(), patch.get_width(), patch.get_height()
        if height <= 0:
            continue
        (left, bottom), (right, top) = to_display([(x, y), (x + width, y + height)])
        overlaps = (
            left < legend.x1 and right > legend.x0 and bottom < legend.y1 and top > legend.y0
        )
        assert not overlaps, (x, height)


@pytest.mark.parametrize("figure_of", [tracking_figure, torque_figure])
def test_time_series_legends_are_inside_and_named_for_display(figure_of):
    results = {name: fake_run() for name in ("pdg", "slotine_li")}
    figure = rendered(figure_of(results, "step"))
    legend = figure.axes[0].get_legend()
    assert inside(legend.get_window_extent(), figure.axes[0].get_window_extent())
    texts = " ".join(text.get_text() for text in legend.get_texts())
    assert "Slotine–Li" in texts
    assert "slotine_li" not in texts


def effort_limit_artists(axis):
    return [child for child in axis.get_children() if child.get_gid() == EFFORT_LIMIT_GID]


def test_torque_figure_draws_the_limit_on_every_joint_that_has_one():
    """A Panda-like arm: the torque nears the limit on one joint only, yet every joint with a
    limit shows it; a joint without one shows none."""
    limits = np.array([87.0, 87.0, 12.0, np.inf])
    run = fake_run(4, peak=0.5, effort_limit=limits)
    run.tau[:, 1] = 80.0 * np.sin(3 * run.t)  # joint 2 near its limit
    figure = rendered(torque_figure({"pdg": run, "pdg_rbfnn": fake_run(4, effort_limit=limits)}))
    for joint, axis in enumerate(figure.axes):
        artists = effort_limit_artists(axis)
        if not np.isfinite(limits[joint]):
            assert artists == []
            continue
        assert len(artists) == 1, joint  # one artist per panel, ± the limit
        levels = sorted(float(segment[0][1]) for segment in artists[0].get_segments())
        assert levels == [-limits[joint], limits[joint]]
        texts = [text.get_text() for text in axis.texts]
        assert any(f"±{limits[joint]:g} N·m" in text for text in texts), texts
    low, high = figure.axes[1].get_ylim()
    assert low < -87.0  # near the limit: the panel spans it
    assert high > 87.0
    low, high = figure.axes[0].get_ylim()
    assert high < 87.0  # far from it: the torque keeps its range, the label says so
    assert any("off the scale" in text.get_text() for text in figure.axes[0].texts)


def test_long_titles_keep_two_lines_and_the_detail_goes_to_the_caption():
    long = "step: ITAE against delay " + "with a very long explanation " * 8
    notes = [
        "PD+G from 3 ms: diverged at t = 0.109 s (|q̇| = 113 rad/s exceeds max_speed 100 rad/s)",
        "PD+G+RBFNN (proposed) from 3 ms: diverged at t = 0.103 s (|q̇| = 114 rad/s "
        "exceeds max_speed 100 rad/s)",
    ]
    figure = line_figure(np.arange(5.0), {"pdg": np.ones(5)}, xlabel="x", ylabel="y")
    set_titles(figure, long, notes)
    rendered(figure)
    title_fits(figure)
    caption = figure._supxlabel
    assert caption is not None
    text = " ".join(caption.get_text().split())
    assert all(" ".join(note.split()) in text for note in notes)
    assert inside(caption.get_window_extent(), figure.bbox)


def test_delay_sweep_title_fits():
    """Both controllers of the step test diverge from 3 ms: the title stays one line, when
    and why each diverged is in the caption."""
    from pdrbf_pin.sweeps import DelaySweep, delay_sweep_figure

    delays = np.arange(6.0)
    sweep = DelaySweep("step", delays)
    reason = "|q̇| = 113 rad/s exceeds max_speed 100 rad/s"
    for name in ("pdg", "pdg_rbfnn"):
        late = delays >= 3
        sweep.itae[name] = np.where(late, np.nan, 0.1)
        sweep.diverged[name] = late
        sweep.notes[name] = [f"diverged at t = 0.109 s ({reason})" if x else None for x in late]
    figure = rendered(delay_sweep_figure(sweep))
    title_fits(figure)
    assert figure._suptitle.get_text() == "step: ITAE against delay (gaps: diverged)"
    caption = " ".join(figure._supxlabel.get_text().split())
    for name in ("PD+G", "PD+G+RBFNN (proposed)"):
        assert f"{name} from 3 ms: diverged at t = 0.109 s ({reason})" in caption
    legend = figure.axes[0].get_legend()
    assert inside(legend.get_window_extent(), figure.axes[0].get_window_extent())


def test_monte_carlo_improvement_figure_of_the_baseline_study():
    """The figure ``sweep montecarlo`` writes for the six baseline controllers: display names
    only, the legend inside, the title within two lines, the divergences in the caption."""
    from pdrbf_pin.sweeps import MonteCarlo, improvement_figure

    rng = np.random.default_rng(2)
    rows = []
    for sample in range(40):
        row = {"sample": sample}
        for name in BASELINE_KEYS:
            diverged = name == "ctc" and sample < 3
            row[f"{name}.itae"] = None if diverged else float(rng.uniform(0.1, 1.0))
            row[f"{name}.diverged"] = diverged
        rows.append(row)
    result = MonteCarlo("baselines_uncertainty", 40, 0.3, 0, list(BASELINE_KEYS), rows)
    figure = rendered(improvement_figure(result))
    axis = figure.axes[0]
    legend = axis.get_legend()
    assert figure.legends == []
    assert inside(legend.get_window_extent(), axis.get_window_extent())
    texts = [text.get_text() for text in legend.get_texts()]
    shown = [text.split(":")[0] for text in texts if not text.startswith(("median", "0 "))]
    assert shown == [label(name) for name in BASELINE_KEYS[1:]]
    assert "ctc" not in " ".join(texts)
    assert axis.get_xlabel() == "ITAE improvement over PD+G [%]"
    title_fits(figure)
    assert "diverged (left out): computed torque 3 of 40 plants" in figure._supxlabel.get_text()


def test_diverged_runs_are_named_in_the_caption_not_the_title():
    diverged = fake_run(diverged=True, diverged_at=0.4, reason="|q̇| = 101 rad/s exceeds 100")
    figure = rendered(tracking_figure({"pdg": diverged, "pdg_rbfnn": fake_run()}, "step"))
    assert figure._suptitle.get_text() == "step"
    assert (
        "PD+G diverged at t = 0.4 s (|q̇| = 101 rad/s exceeds 100)" in figure._supxlabel.get_text()
    )
    title_fits(figure)


def test_a_table_label_names_the_controller_everywhere(tmp_path):
    """A controller keyed by the user (``plain``, ``sigma_mod``) shows its table's ``label``
    in the figures' legends, the Monte Carlo figure and the playback page's title."""
    from conftest import REPO

    from pdrbf_pin.experiments import Experiment, run_experiment, save_run
    from pdrbf_pin.sweeps import MonteCarlo, improvement_figure
    from pdrbf_pin.viewer import Recording, page_title

    sigma = REPO / "experiments" / "robustness" / "sigma_modification.toml"
    experiment = Experiment.load(sigma, ["duration=0.2"])
    shown = {"plain": "plain law (σ = 0)", "sigma_mod": "σ-modification"}
    assert experiment.labels() == shown
    paper = Experiment.load(REPO / "experiments" / "paper" / "step.toml")
    assert paper.labels() == {"pdg": "PD+G", "pdg_rbfnn": "PD+G+RBFNN (proposed)"}
    # The legends of a results directory's figures (figures from save_run's own call).
    out = save_run(run_experiment(experiment), tmp_path / "sigma")
    recording = Recording.load(out)
    assert page_title(recording) == "sigma_modification: plain law (σ = 0) vs σ-modification"
    rows = [
        {"sample": 0, "plain.itae": 1.0, "plain.diverged": False,
         "sigma_mod.itae": 0.5, "sigma_mod.diverged": False},
    ]  # fmt: skip
    result = MonteCarlo("sigma_modification", 1, 0.1, 0, ["plain", "sigma_mod"], rows, shown)
    figure = rendered(improvement_figure(result))
    texts = " ".join(text.get_text() for text in figure.axes[0].get_legend().get_texts())
    assert "σ-modification" in texts
    assert "sigma_mod" not in texts
    assert figure.axes[0].get_xlabel() == "ITAE improvement over plain law (σ = 0) [%]"


def test_save_run_draws_the_legends_in_display_names(tmp_path, monkeypatch):
    from conftest import REPO

    import pdrbf_pin.experiments.results as results
    from pdrbf_pin.experiments import Experiment, run_experiment

    drawn: list[list[str]] = []

    def record(runs, directory, title="", **kwargs):
        drawn.append(list(runs))
        return []

    monkeypatch.setattr(results, "save_result_figures", record)
    sigma = REPO / "experiments" / "robustness" / "sigma_modification.toml"
    results.save_run(run_experiment(Experiment.load(sigma, ["duration=0.1"])), tmp_path / "s")
    assert drawn == [["plain law (σ = 0)", "σ-modification"]]
