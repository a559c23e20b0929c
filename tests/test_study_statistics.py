"""The study report's statistics held to values computed here independently of the code:
the Wilson interval by its closed form, Spearman's rho by ranking with numpy and its p by
the t distribution, Holm's adjustment by its definition on hand examples, the paired
bootstrap interval against a known distribution's median, the Wilcoxon p by enumerating
every sign pattern; and the report itself on a made-up store: its intervals, its paired
differences, a parameter that is significant before the correction and not after it, and
noise seeds that are no parameters (docs/statistics.md)."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.stats import norm, t

from stewart_drake.studies import report as study_report
from stewart_drake.studies.statistics import (
    holm,
    paired_difference,
    proportion_interval,
    rank_correlation,
)

Z = norm.ppf(0.975)


def wilson_closed_form(k: int, n: int, centre_term: float = 2.0) -> tuple[float, float]:
    """(p + z^2/(2n) +/- z sqrt(p(1-p)/n + z^2/(4n^2))) / (1 + z^2/n); ``centre_term`` 3
    is the wrong centre z^2/(3n), to show that the comparison below can fail."""
    p = k / n
    centre = (p + Z * Z / (centre_term * n)) / (1 + Z * Z / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / (1 + Z * Z / n)
    return centre - half, centre + half


def ranks(values) -> np.ndarray:
    """1-based ranks of distinct values (+inf last), by sorting."""
    order = np.argsort(values, kind="stable")
    out = np.empty(len(values))
    out[order] = np.arange(1, len(values) + 1)
    return out


def spearman_by_hand(x, y) -> tuple[float, float]:
    rx, ry = ranks(x), ranks(y)
    n = len(x)
    rho = 1 - 6 * np.sum((rx - ry) ** 2) / (n * (n * n - 1))
    statistic = rho * math.sqrt((n - 2) / (1 - rho * rho))
    return rho, 2 * t.sf(abs(statistic), n - 2)


# ------------------------------------------------------------------------------------------
# Each statistic
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (111, 200), (198, 200), (1, 2)])
def test_the_wilson_interval_is_its_closed_form(k, n):
    low, high = proportion_interval(k, n)
    expected = wilson_closed_form(k, n)
    assert (low, high) == pytest.approx(expected, abs=1e-12)
    wrong = wilson_closed_form(k, n, centre_term=3.0)
    assert abs(wrong[0] - low) > 1e-4 or abs(wrong[1] - high) > 1e-4  # a wrong centre shows


def test_no_trials_is_the_whole_interval():
    assert proportion_interval(0, 0) == (0.0, 1.0)


def test_spearman_is_the_rank_formula_and_an_infinite_error_ranks_last():
    rng = np.random.default_rng(4)
    x = rng.normal(size=30)
    y = x + rng.normal(scale=1.5, size=30)
    assert rank_correlation(x, y) == pytest.approx(spearman_by_hand(x, y), rel=1e-10)
    failed = y.copy()
    failed[np.argmin(y)] = np.inf  # the best sample's run failed: now the worst
    assert rank_correlation(x, failed) == pytest.approx(spearman_by_hand(x, failed), rel=1e-10)
    assert rank_correlation(x, failed)[0] < rank_correlation(x, y)[0]
    both_failed = failed.copy()
    both_failed[3] = np.nan  # a margin where both runs failed: no information, left out
    keep = np.arange(30) != 3
    assert rank_correlation(x, both_failed) == pytest.approx(
        spearman_by_hand(x[keep], failed[keep]), rel=1e-10
    )
    assert all(math.isnan(v) for v in rank_correlation(x, np.ones(30)))  # constant: none


def test_holm_is_its_definition_on_hand_examples():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])  # capped at 1, never decreasing
    # Holm rejects where Bonferroni (p m) would not: 0.02 x 2 = 0.04, Bonferroni 0.06
    p = np.array([0.001, 0.02, 0.2])
    assert holm(p)[1] == pytest.approx(0.04) and p[1] * len(p) > 0.05
    # the smallest p-values of a larger family: the same adjusted values as the whole
    family = np.random.default_rng(1).uniform(0, 0.2, 40)
    smallest = np.sort(family)[:10]
    np.testing.assert_allclose(holm(smallest, family_size=40), np.sort(holm(family))[:10])
    with pytest.raises(ValueError):
        holm(family, family_size=5)


def test_the_paired_bootstrap_covers_a_known_median_at_its_width():
    """Differences drawn from N(0.3, 1): the true median is 0.3 and the median of n draws
    has the standard error sqrt(pi / 2) / sqrt(n) (asymptotically): the 95 % intervals
    cover 0.3 in about 95 % of data sets and are about 2 x 1.96 of that wide."""
    n, covered, widths = 101, 0, []
    rng = np.random.default_rng(7)
    for _ in range(30):
        first = rng.normal(size=n)
        second = first + rng.normal(0.3, 1.0, n)
        result = paired_difference(first, second)
        low, high = result["ci95"]
        covered += low <= 0.3 <= high
        widths.append(high - low)
        assert result["median"] == pytest.approx(np.median(second - first))
    assert covered >= 25  # 95 % of 30: below 25 has probability < 0.01
    assert np.median(widths) == pytest.approx(2 * Z * math.sqrt(math.pi / 2 / n), rel=0.25)


def test_the_bootstrap_resamples_pairs_not_each_side():
    """Common random numbers: both errors share a large plant effect, their difference is
    0.3 +/- 0.01: a paired interval is as narrow as the difference, not as the effect."""
    rng = np.random.default_rng(2)
    first = rng.normal(0, 1.0, 200)
    second = first + 0.3 + rng.normal(0, 0.01, 200)
    low, high = paired_difference(first, second)["ci95"]
    assert low < 0.3 < high and high - low < 0.01


def test_the_wilcoxon_p_is_the_exact_sign_enumeration():
    d = np.array([0.8, -0.3, 1.1, 0.5, -0.9, 1.6, 0.2, 1.3, -0.1, 0.7])
    rank = ranks(np.abs(d))
    observed = rank[d > 0].sum()
    totals = [np.dot(signs, rank) for signs in itertools.product((0, 1), repeat=len(d))]
    totals = np.array(totals)
    expected = min(1.0, 2 * min(np.mean(totals <= observed), np.mean(totals >= observed)))
    result = paired_difference(np.zeros(len(d)), d)
    assert result["wilcoxon_p"] == pytest.approx(expected, rel=1e-12)
    assert result["samples"] == 10


def test_failed_runs_count_as_infinitely_worse_and_double_failures_are_left_out():
    first = np.array([1.0, 1.0, 1.0, np.inf, np.inf])
    second = np.array([1.5, 1.4, np.inf, 2.0, np.inf])
    result = paired_difference(first, second)
    assert result["samples"] == 4  # the pair where both failed says nothing
    assert result["median"] == pytest.approx(np.median([0.5, 0.4, np.inf, -np.inf]))


# ------------------------------------------------------------------------------------------
# The report on a made-up store
# ------------------------------------------------------------------------------------------
CONTROLLERS = ["RNTC", "NCFFC", "PIDFFC"]
SAMPLES = 60
NOISE = 12  # parameters that do nothing


def made_up_store(folder, seed: int = 13):
    """A study's folder: RNTC ahead of NCFFC by about 0.05 mm, PIDFFC far behind (one
    run faulted), the payload mass driving every error, NOISE parameters that do nothing,
    and the noise seed of each sample tied to RNTC's error (it is still no parameter)."""
    rng = np.random.default_rng(seed)
    mass = rng.uniform(0, 12, SAMPLES)
    noise = rng.normal(size=(NOISE, SAMPLES))
    plant = 0.5 + 0.04 * mass + rng.normal(0, 0.05, SAMPLES)
    errors = {
        "RNTC": plant,
        "NCFFC": plant + 0.05 + rng.normal(0, 0.02, SAMPLES),
        "PIDFFC": 2 * plant + rng.normal(0, 0.1, SAMPLES),
    }
    seeds = np.argsort(np.argsort(errors["RNTC"])) * 1000 + 17
    rows = []
    for c, values in errors.items():
        for k in range(SAMPLES):
            status = "faulted" if (c, k) == ("PIDFFC", 5) else "completed"
            row = {"sample": k, "controller": c, "status": status, "message": ""}
            for metric in study_report.METRICS:
                scale = 1.0 if "translation" in metric else 0.2
                row[metric] = float(values[k] * scale)
            row["param.plant.payload_mass"] = float(mass[k])
            row.update({f"param.plant.friction.coulomb[{i}]": noise[i, k] for i in range(NOISE)})
            row["param.length_sensor.seed"] = float(seeds[k])
            rows.append(row)
    (folder / "runs").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "runs" / "part-0000001.parquet")
    manifest = {"kind": "stewart_drake study", "name": "made_up", "controllers": CONTROLLERS}
    manifest.update(base="four_axis", seed=seed, fingerprint="x", source="", study_file="")
    (folder / "study.json").write_text(json.dumps(manifest))
    return errors, mass, noise


@pytest.fixture(scope="module")
def made_up(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study") / "out"
    errors, mass, noise = made_up_store(folder)
    report = study_report.write_report(folder, figure_format="svg")
    return folder, report, errors, mass, noise


def test_the_report_intervals_are_the_wilson_closed_form(made_up):
    _, report, errors, _, _ = made_up
    verdict = report["verdict"]["max_translation_mm"]
    ahead = int(np.sum(errors["RNTC"] < errors["NCFFC"]))
    assert verdict["pairs"]["RNTC < NCFFC"]["count"] == ahead
    assert verdict["pairs"]["RNTC < NCFFC"]["ci95"] == pytest.approx(
        wilson_closed_form(ahead, SAMPLES), abs=1e-12
    )
    assert verdict["ci95"] == pytest.approx(wilson_closed_form(verdict["count"], SAMPLES))


def test_the_report_says_by_how_much_rntc_leads(made_up):
    folder, report, errors, _, _ = made_up
    lead = report["paired_effects"]["max_translation_mm"]["RNTC < NCFFC"]
    assert lead["median"] == pytest.approx(np.median(errors["NCFFC"] - errors["RNTC"]))
    assert 0.03 < lead["ci95"][0] < lead["median"] < lead["ci95"][1] < 0.07
    assert lead["unit"] == "mm" and lead["wilcoxon_p"] < 1e-6
    behind = report["paired_effects"]["max_translation_mm"]["NCFFC < PIDFFC"]
    pidffc = errors["PIDFFC"].copy()
    pidffc[5] = np.inf  # the faulted run counts, as an infinite error
    assert behind["samples"] == SAMPLES
    assert behind["median"] == pytest.approx(np.median(pidffc - errors["NCFFC"]))
    text = (folder / "report.md").read_text()
    assert "## By how much, paired per sample" in text
    assert f"| max translation error | RNTC < NCFFC | {lead['median']:+.3g} mm |" in text


def test_the_sensitivity_is_holm_adjusted_and_changes_a_verdict(made_up):
    """Among NOISE parameters that do nothing, the made-up data hold one whose raw p is
    below 0.05: Holm's correction takes it back (not bold), while the payload mass stays."""
    folder, report, errors, mass, noise = made_up
    y = errors["RNTC"]
    tested = {"plant.payload_mass": mass}
    tested |= {f"plant.friction.coulomb[{i}]": noise[i] for i in range(NOISE)}
    tested |= {
        "plant.friction.coulomb[mean]": noise.mean(axis=0),
        "plant.friction.coulomb[rms]": np.sqrt((noise**2).mean(axis=0)),
    }
    raw = {name: spearman_by_hand(x, y) for name, x in tested.items()}
    names = list(raw)
    adjusted = dict(zip(names, holm([raw[n][1] for n in names])))
    ranked = report["sensitivity"]["max_translation_mm"]["RNTC"]
    assert report["sensitivity_tested"]["max_translation_mm"]["RNTC"] == len(tested)
    for name, rho, p in ranked:
        assert rho == pytest.approx(raw[name][0], rel=1e-9)
        assert p == pytest.approx(adjusted[name], rel=1e-9)
    chance = [n for n in names if raw[n][1] < 0.05 and n != "plant.payload_mass"]
    assert chance, "the made-up data should hold a parameter significant by chance"
    reported = {name: p for name, _, p in ranked}
    section = (folder / "report.md").read_text().split("**max translation error**")[1]
    row = next(line for line in section.splitlines() if line.startswith("| RNTC | "))
    assert "**`plant.payload_mass`" in row
    for name in chance:
        assert reported[name] >= 0.05  # the correction changed the verdict
        assert f"**`{name}`" not in row
    assert f"`{chance[0]}`" in row  # shown among the strongest five, not bold


def test_noise_seeds_are_no_sensitivity_parameters(made_up):
    folder, report, _, _, _ = made_up
    rows = study_report.load_table(folder)[1]
    assert "length_sensor.seed" not in study_report.parameter_columns(rows)
    for targets in report["sensitivity"].values():
        for ranked in targets.values():
            assert all("seed" not in name for name, _, _ in ranked)


def test_the_report_states_its_methods_and_draws_the_asked_format(made_up):
    folder, report, _, _, _ = made_up
    assert set(report["statistics"]) >= {"interval", "multiple_comparisons", "paired_difference"}
    assert report["figures"] and all(name.endswith(".svg") for name in report["figures"])
    text = (folder / "report.md").read_text()
    assert "![paired](paired.svg)" in text and "Holm-adjusted p < 0.05" in text
    assert "Bonferroni" not in text


def test_the_committed_study_report_holds_the_closed_forms():
    """docs/robustness/report.json (restated by docs/robustness/restate_report.py): every
    interval is Wilson's closed form of its count, every adjusted p Holm's definition over
    the stated family from its rho, and no noise seed is listed."""
    path = Path(__file__).resolve().parents[1] / "docs" / "robustness" / "report.json"
    committed = json.loads(path.read_text())
    n = committed["samples"]
    for v in committed["verdict"].values():
        for f in (v, *v["pairs"].values()):
            assert f["ci95"] == pytest.approx(wilson_closed_form(f["count"], n), abs=1e-12)
    for metric, targets in committed["sensitivity"].items():
        for target, ranked in targets.items():
            m = committed["sensitivity_tested"][metric][target]
            p = [spearman_by_hand_p(rho, n) for _, rho, _ in ranked]
            assert p == sorted(p)  # the strongest first: the smallest p first
            running = 0.0
            for i, (name, _, adjusted) in enumerate(ranked):
                running = max(running, min(1.0, (m - i) * p[i]))
                assert adjusted == pytest.approx(running, rel=1e-9), (metric, target, name)
                assert not name.endswith(".seed")
    assert "Bonferroni" not in (path.parent / "report.md").read_text()


def spearman_by_hand_p(rho: float, n: int) -> float:
    return 2 * t.sf(abs(rho) * math.sqrt((n - 2) / (1 - rho * rho)), n - 2)
