"""Figures a control engineer reads at a glance: no two texts of a figure overlap (checked on
the rendered text boxes of every figure saved here), every axis names its unit, the bar
chart draws the paper's upper and lower bounds differently with a legend and puts each
value on its bar on a log axis, the fade-in band is labelled, the study's parameter axes
carry their units, and the formats png, svg and pdf are written."""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Text

from stewart_drake.experiments.figure_files import FIGURE_FORMATS, check_figure_format
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.reproduction import figures, report
from stewart_drake.studies import report as study_report

#: An axis label names its unit in parentheses, or is categorical.
UNIT_LABEL = re.compile(r"\(([^()]+)\)\s*$")
CATEGORICAL = {"controller"}


def drawn_texts(fig) -> list[Text]:
    """Every text the rendered figure shows: titles, labels, legends, annotations and the
    tick labels inside their axis's view (an axis turned off shows none)."""
    fig.canvas.draw()
    ticks, shown = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            span = abs(hi - lo) * 1e-9
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                for label in (tick.label1, tick.label2):
                    ticks.add(id(label))
                    inside = lo - span <= tick.get_loc() <= hi + span
                    if ax.axison and axis.get_visible() and inside and label.get_visible():
                        shown.append(label) if label.get_text().strip() else None
    for text in fig.findobj(Text):
        if id(text) not in ticks and text.get_visible() and text.get_text().strip():
            if text.axes is None or text.axes.axison or text is text.axes.title:
                shown.append(text)
    return shown


def overlapping_texts(fig, tolerance_px: float = 1.0) -> list[tuple[str, str]]:
    """The pairs of drawn texts whose boxes overlap by more than ``tolerance_px``."""
    renderer = fig.canvas.get_renderer()
    texts = drawn_texts(fig)
    boxes = [t.get_window_extent(renderer) for t in texts]
    pairs = []
    for i in range(len(texts)):
        for j in range(i + 1, len(texts)):
            a, b = boxes[i], boxes[j]
            dx = min(a.x1, b.x1) - max(a.x0, b.x0)
            dy = min(a.y1, b.y1) - max(a.y0, b.y0)
            if dx > tolerance_px and dy > tolerance_px:
                pairs.append((texts[i].get_text(), texts[j].get_text()))
    return pairs


def axis_labels(fig) -> list[str]:
    return [
        label
        for ax in fig.axes
        if ax.axison
        for label in (ax.get_xlabel(), ax.get_ylabel())
        if label.strip()
    ]


@pytest.fixture
def saved(monkeypatch):
    """Every figure saved during the test, checked for overlapping texts as it is saved."""
    found = []
    original = Figure.savefig

    def checking_savefig(self, *args, **kwargs):
        found.append((self, overlapping_texts(self), axis_labels(self), self.legends))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checking_savefig)
    return found


def assert_readable(saved, count):
    assert len(saved) == count
    for fig, overlaps, labels, _ in saved:
        assert overlaps == [], overlaps
        for label in labels:
            assert label in CATEGORICAL or UNIT_LABEL.search(label), label


# ------------------------------------------------------------------------------------------
# The check itself
# ------------------------------------------------------------------------------------------
def test_the_overlap_check_finds_overlapping_texts_and_only_those():
    fig = plt.figure(figsize=(4, 3))
    ax = fig.add_subplot()
    ax.text(0.5, 0.5, "first label")
    ax.text(0.5, 0.5, "second label")  # on top of the first
    ax.text(0.05, 0.05, "apart")
    assert overlapping_texts(fig) == [("first label", "second label")]
    crowded = plt.figure(figsize=(2, 2))
    crowded.add_subplot().set_xticks(np.arange(40), [f"label {i}" for i in range(40)])
    assert len(overlapping_texts(crowded)) > 10  # tick labels crowding each other count too
    plt.close("all")


# ------------------------------------------------------------------------------------------
# The reproduction's figures
# ------------------------------------------------------------------------------------------
TABLE = {  # the committed reproduction's numbers (docs/reproduce_report.json), rounded
    "single_axis_roll": {
        "RNTC": (0.457, 0.0511),
        "NCFFC": (0.277, 0.0573),
        "PIDFFC": (3.73, 0.667),
        "PID": (3.17, 1.08),
    },
    "four_axis": {
        "RNTC": (0.231, 0.041),
        "NCFFC": (0.227, 0.0731),
        "PIDFFC": (0.269, 0.316),
        "PID": (2.54, 1.28),
    },
    "four_axis_payload": {
        "RNTC": (0.7, 0.0356),
        "NCFFC": (0.698, math.nan),  # no result: drawn as such
        "PIDFFC": (0.424, 0.391),
        "PID": (2.46, 1.66),
    },
}


def test_the_bar_chart_tells_upper_from_lower_bounds_and_shows_every_value(saved, tmp_path):
    figures.max_error_bars(TABLE, tmp_path / "fig14.png", report.paper_bounds(), report.TITLES)
    assert_readable(saved, 1)
    fig, _, _, legends = saved[0]
    (legend,) = legends
    entries = {t.get_text(): h for t, h in zip(legend.get_texts(), legend.legend_handles)}
    upper = entries["paper's upper bound (error < value)"]
    lower = entries["paper's lower bound (error > value)"]
    assert (upper.get_marker(), lower.get_marker()) == ("v", "^")  # pointing to the allowed side
    assert upper.get_linestyle() != lower.get_linestyle()
    four_axis_mm, four_axis_deg = fig.axes[2], fig.axes[3]
    for ax, col in ((four_axis_mm, 0), (four_axis_deg, 1)):
        assert ax.get_yscale() == "log"  # PID's bars do not squash the others
        marks = {
            (line.get_marker(), round(float(line.get_ydata()[0]), 6))
            for line in ax.get_lines()
            if line.get_marker() in ("v", "^")
        }
        expected = {
            ({"below": "v", "above": "^"}[comparison], value)
            for c, bounds in report.paper_bounds()["four_axis"].items()
            for value, comparison in [bounds[col]]
        }
        assert marks == expected
        values = {t.get_text() for t in ax.texts}
        assert {f"{TABLE['four_axis'][c][col]:.3g}" for c in TABLE["four_axis"]} <= values
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert ticks[0].endswith("paper < 0.4" if col == 0 else "paper < 0.3")
        assert ticks[1].endswith("paper > 0.5" if col == 0 else "paper > 0.4")
    # the paper's point, RNTC against NCFFC, in each panel's title
    assert "RNTC - NCFFC: -0.032 deg, -44 %" in four_axis_deg.get_title()
    assert "no result" in {t.get_text() for t in fig.axes[5].texts}


def test_the_papers_figures_label_the_fade_in_and_name_their_units(saved, tmp_path):
    t = np.arange(0, 5.0, 0.003)
    wave = np.column_stack([np.sin(2 * np.pi * 0.5 * t + k) * 1e-4 for k in range(6)])
    figures.six_dof_errors(
        t, {"RNTC": wave, "NCFFC": 2 * wave}, "Fig. 13: a title", tmp_path / "a.png", 1.0
    )
    ell = 0.435 + 1e-3 * wave
    figures.length_errors(t, ell, ell + 2e-7, 0.435, "Fig. 5: a title", tmp_path / "b.png", 1.0)
    rates = np.column_stack([np.sin(t), np.cos(t), 0 * t])
    figures.rate_check(t, rates, rates + 1e-3, "Fig. 6: a title", tmp_path / "c.png", 0, 1.0)
    assert_readable(saved, 3)
    for fig, _, _, legends in saved:
        labels = {t.get_text() for legend in legends for t in legend.get_texts()}
        assert figures.FADE_IN_LABEL in labels, labels
    first = {t.get_text() for t in saved[0][3][0].get_texts()}
    assert {"RNTC", "NCFFC"} <= first


@pytest.mark.parametrize("fmt, magic", [("png", b"\x89PNG"), ("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_each_figure_format_is_written(tmp_path, fmt, magic):
    path = figures.max_error_bars(TABLE, tmp_path / f"fig14.{fmt}", report.paper_bounds())
    assert path.read_bytes().startswith(magic)


def test_a_figure_format_outside_the_list_is_refused_in_one_line(tmp_path, capsys):
    assert FIGURE_FORMATS == ("png", "svg", "pdf")
    with pytest.raises(ConfigurationError, match="allowed one of png, svg, pdf"):
        check_figure_format("jpg")
    from stewart_drake import cli

    study = str(Path(__file__).resolve().parents[1] / "diagrams" / "robustness.yaml")
    for command in (["reproduce"], ["study", study]):
        code = cli.main([*command, "--out", str(tmp_path / "out"), "--figure-format", "jpg"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "--figure-format = 'jpg'" in err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# The study's figures
# ------------------------------------------------------------------------------------------
def study_rows(samples: int = 40, seed: int = 3) -> dict:
    """Made-up rows of a study: four controllers on the same plants, RNTC ahead of NCFFC
    ahead of PIDFFC, two uncertain parameters (one list) and the noise seed."""
    rng = np.random.default_rng(seed)
    mass, coulomb = rng.uniform(0, 12, samples), rng.uniform(30, 90, (samples, 2))
    base = 0.5 + 0.05 * mass + rng.normal(0, 0.05, samples)
    errors = {"RNTC": base, "NCFFC": base * 1.1, "PIDFFC": base * 2 + 0.01 * coulomb[:, 0]}
    errors["PID"] = base * 3
    rows = {k: [] for k in ("sample", "controller", "status")}
    for c, e in errors.items():
        rows["sample"] += list(range(samples))
        rows["controller"] += [c] * samples
        rows["status"] += ["completed"] * samples
        for metric in study_report.METRICS:
            rows.setdefault(metric, []).extend(e if "translation" in metric else e / 5)
        rows.setdefault("param.plant.payload_mass", []).extend(mass)
        for i in range(2):
            rows.setdefault(f"param.plant.friction.coulomb[{i}]", []).extend(coulomb[:, i])
        rows.setdefault("param.length_sensor.seed", []).extend(rng.integers(0, 2**31, samples))
    return {
        k: np.array(v, dtype=object if k in ("controller", "status") else float)
        for k, v in rows.items()
    } | {"sample": np.array(rows["sample"])}


def test_the_study_figures_name_every_axis_with_its_unit(saved, tmp_path):
    rows = study_rows()
    controllers = ["RNTC", "NCFFC", "PIDFFC", "PID"]
    names = study_report.plot_distributions(rows, controllers, tmp_path)
    names += study_report.plot_paired(rows, controllers, tmp_path)
    sens = study_report.sensitivity(rows, controllers, "max_translation_mm")
    names += study_report.plot_sensitivity(rows, sens, "max_translation_mm", tmp_path)
    assert_readable(saved, 4)
    labels = saved[-1][2]
    assert "plant.payload_mass (kg)" in labels
    assert any(
        label.startswith("plant.friction.coulomb[") and label.endswith("(N)") for label in labels
    )
    assert "log(NCFFC/RNTC) of the max translation error (-)" in labels
    assert all("seed" not in label for label in labels)  # the noise seed is no parameter


def test_every_uncertain_field_of_a_plant_has_a_unit():
    """Every numeric field a study may make uncertain (the plant side of a scenario) has an
    SI unit in the study report's table, the noise seeds aside."""
    import dataclasses

    from stewart_drake.experiments.scenarios import load_scenario
    from stewart_drake.experiments.uncertainty import PLANT_SIDE

    scenario = load_scenario(text="{}")
    fields = []

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            elif value is None or (
                isinstance(value, (int, float, list)) and not isinstance(value, bool)
            ):
                fields.append(f"{prefix}{f.name}")

    for part in PLANT_SIDE:
        walk(getattr(scenario, part.rstrip(".")), part)
    assert len(fields) > 30 and "plant.model_errors.rotor_inertia" in fields
    missing = [
        f for f in fields if not f.endswith(".seed") and study_report.parameter_unit(f) == "?"
    ]
    assert missing == []
    assert study_report.parameter_unit("plant.calibration.base_point_errors[2][0]") == "m"
    assert study_report.parameter_label("plant.friction.breakaway_ratio") == (
        "plant.friction.breakaway_ratio (-)"
    )
