"""The scenario's ``hil:`` section: how the rig and the controller stack talk over LCM
when they run as two processes (docs/hardware_in_the_loop.md)."""

import math
from dataclasses import dataclass

from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD

#: LCM's own default bus: UDP multicast on the local subnet, ttl 0 (this host only).
DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
MAX_WATCHDOG_SAMPLES = 1000
COMMAND_TIMINGS = ("sample_start", "on_arrival")


@dataclass
class HilConfig:
    """Channels, watchdogs and start-up of the two-process loop (samples of 3 ms, s).

    ``command_timing``: when the rig's drives take the command that answers status k:
    ``sample_start`` (default; the direct loop's and the paper's assumption that the
    computation takes no time) applies it from t_k, the rig holding sample k's integration
    until it arrives or ``command_deadline`` (wall time after the status) has passed;
    ``on_arrival`` applies it from the moment it arrives (the latency in the loop: a real
    machine's drives). A command that misses its sample applies from the next.
    ``command_watchdog_samples``: the rig removes the forces (and keeps them off) when
    no new command has come for that many samples in a row. ``status_watchdog_samples``:
    the controller calls the status stream stale after that many sample periods of wall
    time without a status, and starts the controlled stop. ``stale_exit_time``: the
    controller then ends the run if no status comes back for that long. ``start_timeout``:
    how long each process waits for the other at the start."""

    lcm_url: str = DEFAULT_LCM_URL
    status_channel: str = "STEWART_STATUS"
    command_channel: str = "STEWART_COMMAND"
    command_timing: str = "sample_start"
    command_deadline: float = 0.002
    command_watchdog_samples: int = 5
    status_watchdog_samples: int = 5
    stale_exit_time: float = 1.0
    start_timeout: float = 30.0

    @property
    def command_watchdog_time(self) -> float:
        return self.command_watchdog_samples * SAMPLE_PERIOD

    @property
    def status_watchdog_time(self) -> float:
        return self.status_watchdog_samples * SAMPLE_PERIOD

    def validate(self, prefix: str = "hil") -> None:
        require(
            isinstance(self.lcm_url, str) and "://" in self.lcm_url,
            f"{prefix}.lcm_url",
            self.lcm_url,
            "an LCM URL such as udpm://239.255.76.67:7667?ttl=0 or memq://",
        )
        for name in ("status_channel", "command_channel"):
            value = getattr(self, name)
            require(
                isinstance(value, str) and value.isprintable() and 0 < len(value) <= 63,
                f"{prefix}.{name}",
                value,
                "a channel name of 1-63 printable characters",
            )
        require(
            self.status_channel != self.command_channel,
            f"{prefix}.command_channel",
            self.command_channel,
            f"a channel other than status_channel ({self.status_channel!r})",
        )
        require(
            self.command_timing in COMMAND_TIMINGS,
            f"{prefix}.command_timing",
            self.command_timing,
            f"one of {', '.join(COMMAND_TIMINGS)}",
        )
        require(
            isinstance(self.command_deadline, (int, float))
            and math.isfinite(self.command_deadline)
            and 0 < self.command_deadline < SAMPLE_PERIOD,
            f"{prefix}.command_deadline",
            self.command_deadline,
            f"(0, {SAMPLE_PERIOD}) s of wall time after the status",
        )
        for name in ("command_watchdog_samples", "status_watchdog_samples"):
            value = getattr(self, name)
            require(
                isinstance(value, int) and 1 <= value <= MAX_WATCHDOG_SAMPLES,
                f"{prefix}.{name}",
                value,
                f"an integer in [1, {MAX_WATCHDOG_SAMPLES}] (samples of 3 ms)",
            )
        for name, high in (("stale_exit_time", 60.0), ("start_timeout", 3600.0)):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float)) and math.isfinite(value) and 0 < value <= high,
                f"{prefix}.{name}",
                value,
                f"(0, {high:g}] s",
            )
