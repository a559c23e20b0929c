"""The report's claims table (stewart_drake/reproduction/criteria.py, report.PAPER_CLAIMS):
the same verdicts as the sentence-writing report.py had before it (frozen in
tests/data/report_cases.json on five fixed sets of summaries: the measured 5 s runs and
made-up variants that flip the verdicts), in report.json and in report.md; each comparison
kind against hand-made values; the README's table rendered from report.json."""

import json
import re
from pathlib import Path

import pytest

from stewart_drake.digital.gains import PAPER_CONTROLLERS, ControllerConfig
from stewart_drake.reproduction import criteria, report
from stewart_drake.reproduction.criteria import FAILS, HOLDS, NO_DATA, PARTLY, TIE, Criterion

HERE = Path(__file__).resolve().parent
CASES = json.loads((HERE / "data" / "report_cases.json").read_text())["cases"]
CONFIGS = {k: ControllerConfig(kind=k) for k in PAPER_CONTROLLERS}


def built(case: str) -> dict:
    c = CASES[case]
    return report.build(c["summaries"], c["checks"], CONFIGS, c["settings"], [])


def old_view(rows: dict) -> dict:
    """The new rows in the old report's terms: it had one verdict for 'RNTC best over all
    6 DOF' (both measures), the new table one row per measure."""
    view = dict(rows)
    pair = [view.pop(f"single_axis_roll.best.{m}") for m in ("translation", "rotation")]
    view["single_axis_roll.best"] = (
        NO_DATA if NO_DATA in pair else HOLDS if pair == [HOLDS, HOLDS] else FAILS
    )
    return view


#: Where the new table states a verdict the old report left out, and why.
NEW_VERDICTS = {
    # The old payload sentences needed the unloaded four-axis run of the same controller (to
    # print the loaded/unloaded ratio); its RNTC run failed here, the payload runs did not.
    ("some_failed", "four_axis_payload.rntc_vs_ncffc.translation"): TIE,
    ("some_failed", "four_axis_payload.rntc_vs_ncffc.rotation"): HOLDS,
}


@pytest.mark.parametrize("case", list(CASES))
def test_verdicts_are_the_old_reports(case):
    data = built(case)
    rows = {r["id"]: r["verdict"] for r in data["claims"]}
    expected = dict(CASES[case]["verdicts"])
    for (where, claim), verdict in NEW_VERDICTS.items():
        if where == case:
            assert expected[claim] == NO_DATA
            expected[claim] = verdict
    got = old_view(rows)
    assert {k: got[k] for k in expected} == expected
    # every verdict kind the old report could state is covered by the fixture
    assert set(criteria.VERDICTS) <= {v for c in CASES.values() for v in c["verdicts"].values()}
    # report.md carries the same verdicts, one table line per claim
    text = report.markdown(data)
    for claim, verdict in rows.items():
        shown = f"**{verdict}**" if verdict == FAILS else verdict
        assert re.search(rf"^\| {re.escape(claim)} \| .* \| {re.escape(shown)} \| ", text, re.M), (
            claim
        )
    json.dumps(data)  # report.json is plain JSON


def test_the_reading_has_one_sentence_per_claim_and_the_old_findings():
    data = built("measured")
    reading = " ".join(data["reading"])
    assert "Four-axis, max rotational error: RNTC < NCFFC < PIDFFC: holds" in reading
    assert (
        "Four-axis, max translational error: RNTC < NCFFC < PIDFFC: does NOT hold "
        "(NCFFC < RNTC < PIDFFC" in reading
    )
    assert "r0 / (1 - k3) = 10.8" in reading  # the old explanation of NCFFC ahead of RNTC
    assert "12 kg" in reading and "The payload's weight is a static load" in reading
    assert "None" not in reading


def test_adding_a_claim_is_one_entry():
    extra = Criterion(
        "four_axis.pid_worst",
        "four_axis",
        ("PIDFFC", "PID"),
        "max_translation_mm",
        "ranking",
        "PID worst",
        "test",
    )
    c = CASES["measured"]
    data = report.build(
        c["summaries"],
        c["checks"],
        CONFIGS,
        c["settings"],
        [],
        claims=report.PAPER_CLAIMS + (extra,),
    )
    (row,) = [r for r in data["claims"] if r["id"] == "four_axis.pid_worst"]
    assert row["verdict"] == HOLDS and "PIDFFC < PID" in row["measured"]
    assert "PID worst: holds" in " ".join(data["reading"])


@pytest.mark.parametrize(
    "comparison, bound, partial, values, verdict",
    [
        ("below", 1.0, None, [0.5], HOLDS),
        ("below", 1.0, None, [1.5], FAILS),
        ("below", 1.0, 2.0, [1.5], PARTLY),
        ("below", 1.0, 2.0, [2.5], FAILS),
        ("above", 1.0, 0.5, [1.5], HOLDS),
        ("above", 1.0, 0.5, [0.7], PARTLY),
        ("above", 1.0, 0.5, [0.2], FAILS),
        ("ranking", None, None, [1, 2, 3], HOLDS),
        ("ranking", None, None, [1, 3, 2], FAILS),
        ("best", None, None, [1, 2, 0.5], FAILS),
        ("best", None, None, [0.4, 2, 0.5], HOLDS),
        ("not_best", None, None, [0.6, 2, 0.5], HOLDS),
        ("not_best", None, None, [0.4, 2, 0.5], FAILS),
    ],
)
def test_each_comparison(comparison, bound, partial, values, verdict):
    names = ("A", "B", "C")[: len(values)]
    c = Criterion(
        "t",
        "e",
        names,
        "max_translation_mm",
        comparison,
        "t",
        "test",
        bound=bound,
        partial=partial,
    )
    sources = {"e": {n: {"max_translation_mm": v} for n, v in zip(names, values)}}
    (row,) = criteria.evaluate([c], sources)
    assert row.verdict == verdict


@pytest.mark.parametrize("ratio, verdict", [(1.2, HOLDS), (1.04, TIE), (0.97, TIE), (0.9, FAILS)])
def test_two_entry_ranking_with_a_tie_margin(ratio, verdict):
    c = Criterion("t", "e", ("A", "B"), "max_translation_mm", "ranking", "t", "t", tie=0.05)
    sources = {"e": {"A": {"max_translation_mm": 1.0}, "B": {"max_translation_mm": ratio}}}
    assert criteria.evaluate([c], sources)[0].verdict == verdict


@pytest.mark.parametrize(
    "entry",
    [
        None,
        {"status": "failed"},
        {"status": "completed", "max_translation_mm": float("nan")},
        {"status": "diverged", "max_translation_mm": 0.1},
    ],
)
def test_no_result_is_no_data(entry):
    c = Criterion("t", "e", ("A",), "max_translation_mm", "below", "t", "t", bound=1.0)
    sources = {"e": {} if entry is None else {"A": entry}}
    (row,) = criteria.evaluate([c], sources)
    assert row.verdict == NO_DATA and row.values == {"A": None}
    assert "no verdict" in criteria.sentence(row)[0]


def test_cross_experiment_addressing():
    c = Criterion("t", "b", ("b/A", "a/A"), "max_translation_mm", "ranking", "t", "t")
    sources = {"a": {"A": {"max_translation_mm": 2.0}}, "b": {"A": {"max_translation_mm": 1.0}}}
    assert criteria.evaluate([c], sources)[0].verdict == HOLDS


def test_paper_bounds_and_cells_come_from_the_claims():
    below, above = "below", "above"
    assert report.paper_bounds() == {
        "four_axis": {
            "RNTC": ((0.4, below), (0.3, below)),
            "NCFFC": ((0.5, above), (0.4, above)),
            "PIDFFC": ((1.0, above), (1.5, above)),
        }
    }
    assert report._paper_cell("four_axis", "NCFFC", "max_rotation_deg") == "> 0.4"
    assert report._paper_cell("single_axis_roll", "RNTC", "max_translation_mm") == "best overall"
    assert report._paper_cell("four_axis", "PID", "max_translation_mm") == "-"


def test_readme_table_is_rendered_from_the_report():
    """README.md's results table is readme_table() of docs/reproduce_report.json (the
    `stewart-drake reproduce` run its figures come from): regenerate both together with
    `python -m stewart_drake.reproduction.report README.md results/reproduce/report.json`."""
    readme = (HERE.parent / "README.md").read_text()
    data = json.loads((HERE.parent / "docs" / "reproduce_report.json").read_text())
    block = readme.split(report.README_BEGIN)[1].split(report.README_END)[0].strip()
    assert block == report.readme_table(data)
    assert "| four-axis (Figs. 11-13) | RNTC |" in block and "| < 0.4 |" in block
