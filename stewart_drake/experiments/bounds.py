"""A run's verdict beside its status: the scenario's ``bounds:``.

A run that completes but whose tracking error or saturation leaves the configured bounds is
flagged: :func:`check_bounds` lists the violations for ``summary.json`` and the CLI exits 1.
The figures are those of :func:`.metrics.summarize` (the plant's true pose against the
command, from ``logging.metrics_start`` on). The defaults hold for every paper experiment
under every controller (PID's 2.4 mm / 1.7 deg included) with a margin of about 2x.
"""

import math
from dataclasses import dataclass

from stewart_drake.framework.errors import SelfChecking, require

#: The paper's claim for RNTC on the four-axis command (Sec. 4.2, Figs. 11-13): its max
#: translation and rotation errors stay below these (mm, deg).
PAPER_RNTC_BOUNDS = {"max_translation_mm": 0.4, "max_rotation_deg": 0.3}
#: summary key -> bounds field, for the checks of check_bounds.
CHECKS = (
    ("max_translation_mm", "max_translation_mm"),
    ("max_rotation_deg", "max_rotation_deg"),
    ("saturated_fraction", "max_saturated_fraction"),
)


@dataclass
class RunBounds(SelfChecking):
    """Bounds on a run's figures of merit (mm, deg, fraction of cylinder-samples)."""

    enabled: bool = True
    max_translation_mm: float = 5.0
    max_rotation_deg: float = 3.0
    max_saturated_fraction: float = 0.01

    def validate(self, prefix: str = "bounds") -> None:
        require(isinstance(self.enabled, bool), f"{prefix}.enabled", self.enabled, "true or false")
        for name, hi in (
            ("max_translation_mm", 1e3),
            ("max_rotation_deg", 90.0),
            ("max_saturated_fraction", 1.0),
        ):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
                and 0 < value <= hi,
                f"{prefix}.{name}",
                value,
                f"(0, {hi:g}]",
            )


def check_bounds(summary: dict, bounds: RunBounds) -> list[str]:
    """The violated bounds, one sentence each (empty: within bounds, or not checked)."""
    if not bounds.enabled or not summary.get("samples"):
        return []
    out = []
    for key, name in CHECKS:
        value, limit = summary.get(key), getattr(bounds, name)
        if value is not None and not value <= limit:  # NaN is a violation
            out.append(f"{key} = {value:.4g} > bounds.{name} = {limit:g}")
    return out
