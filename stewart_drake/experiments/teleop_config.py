"""The scenario's ``teleop:`` section: moving the platform by hand in Meshcat
(``stewart-drake teleop``; docs/teleoperation.md)."""

import math
from dataclasses import dataclass, field

from stewart_drake.digital.reference_filter import ReferenceFilterConfig
from stewart_drake.framework.errors import require


@dataclass
class TeleopConfig:
    """``slider_range``: how far each pose slider reaches from the scenario's initial pose
    (x, y, z in mm; roll, pitch, yaw in deg). ``gamepad_speed``: a full stick's rate (mm/s,
    deg/s). ``stroke_margin``: the request is kept at least this far (mm) from either end
    of every leg's stroke, besides the other workspace limits (docs/workspace.md).
    ``input_rate``: how often the sliders and the gamepad are read (Hz). ``filter``: the
    reference filter between the request and the controller
    (:class:`~stewart_drake.digital.reference_filter.ReferenceFilterConfig`)."""

    slider_range: list[float] = field(default_factory=lambda: [60.0, 60.0, 50.0, 10.0, 10.0, 20.0])
    gamepad_speed: list[float] = field(default_factory=lambda: [30.0, 30.0, 20.0, 5.0, 5.0, 10.0])
    stroke_margin: float = 5.0
    input_rate: float = 30.0
    filter: ReferenceFilterConfig = field(default_factory=ReferenceFilterConfig)

    def validate(self, prefix: str = "teleop") -> None:
        for name in ("slider_range", "gamepad_speed"):
            values = getattr(self, name)
            require(
                len(values) == 6 and all(math.isfinite(v) and v > 0 for v in values),
                f"{prefix}.{name}",
                values,
                "6 positive values (x, y, z in mm; roll, pitch, yaw in deg)",
            )
        require(
            math.isfinite(self.stroke_margin) and 0 <= self.stroke_margin < 50,
            f"{prefix}.stroke_margin",
            self.stroke_margin,
            "[0, 50) mm",
        )
        require(
            math.isfinite(self.input_rate) and 1 <= self.input_rate <= 333,
            f"{prefix}.input_rate",
            self.input_rate,
            "[1, 333] Hz",
        )
        self.filter.validate(f"{prefix}.filter")
