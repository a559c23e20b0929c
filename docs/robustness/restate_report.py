"""Restate the committed report of the 800-run study (``report.json`` and ``report.md``
beside this file) with the study report's present statistics (docs/statistics.md), from
the report itself: the study's per-sample rows were not kept, and its 800 runs are not
repeated for this.

What report.json holds enough to recompute, and is recomputed:

- every Wilson interval, from its count and number of samples (scipy's binomtest);
- the sensitivity's adjusted p-values, by Holm's method instead of Bonferroni's: each
  listed rho's two-sided p (n = 200, Student's t with n - 2 degrees of freedom, as
  ``scipy.stats.spearmanr`` computes it), adjusted over the parameters the study tested
  less the two noise seeds, which are not parameters and are dropped from the lists. The
  family's size comes from the earlier Bonferroni values (p_adjusted / p = 111 for every
  unclipped entry: 109 parameters and the 2 seeds). Holm's value for the i-th smallest p
  depends only on the i smallest and the family's size, and each list holds its target's
  smallest: the restated values are exact.

What it does not hold: the paired differences (they need each sample's errors); the
restated report says so. The figures are the original report's (the titles of the
sensitivity plots quote the Bonferroni-adjusted p).

    python docs/robustness/restate_report.py
"""

import json
import math
from pathlib import Path

from scipy.stats import t

from stewart_drake.studies.report import STATISTICS, markdown
from stewart_drake.studies.statistics import holm, proportion_interval

HERE = Path(__file__).resolve().parent
#: Drawn per sample by ``uncertainty.resample_noise_seeds: true`` (diagrams/robustness.yaml).
NOISE_SEEDS = ("length_sensor.seed", "rate_gyro.seed")
NOTE = (
    "Not available for this study: its per-sample rows were not kept beside the report, "
    "and the 800 runs were not repeated to restate it (`restate_report.py`). A study run "
    "now reports them."
)


def spearman_p(rho: float, n: int) -> float:
    statistic = rho * math.sqrt((n - 2) / (1 - rho * rho))
    return float(2 * t.sf(abs(statistic), n - 2))


def family_size(report: dict) -> dict:
    """``{metric: {target: parameters tested}}``: stored, or inferred from Bonferroni's
    p_adjusted / p less the noise seeds."""
    if "sensitivity_tested" in report:
        return report["sensitivity_tested"]
    n = report["samples"]
    ratios = {
        round(p / spearman_p(rho, n))
        for targets in report["sensitivity"].values()
        for ranked in targets.values()
        for _, rho, p in ranked
        if p < 1
    }
    (tested,) = ratios  # one family size for every target
    size = tested - len(NOISE_SEEDS)
    return {
        m: {target: size for target in targets} for m, targets in report["sensitivity"].items()
    }


def restate(report: dict) -> dict:
    n = report["samples"]
    sizes = family_size(report)
    for v in report["verdict"].values():
        for fraction in (v, *v["pairs"].values()):
            fraction["ci95"] = list(proportion_interval(fraction["count"], fraction["samples"]))
    for m, targets in report["sensitivity"].items():
        for target, ranked in targets.items():
            kept = [(name, rho) for name, rho, _ in ranked if name not in NOISE_SEEDS]
            adjusted = holm([spearman_p(rho, n) for _, rho in kept], sizes[m][target])
            targets[target] = [[name, rho, float(p)] for (name, rho), p in zip(kept, adjusted)]
    report["sensitivity_tested"] = sizes
    report["paired_effects"] = {}
    report["paired_effects_note"] = NOTE
    report["statistics"] = dict(
        STATISTICS,
        restated="from the earlier report.json by docs/robustness/restate_report.py: the "
        "Wilson intervals from their counts, Holm's p from each rho, the noise seeds dropped",
    )
    return report


def main() -> None:
    report = restate(json.loads((HERE / "report.json").read_text()))
    (HERE / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (HERE / "report.md").write_text(markdown(report))
    print(f"restated {HERE / 'report.json'} and report.md")


if __name__ == "__main__":
    main()
