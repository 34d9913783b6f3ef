"""``[options]`` of a stepper device file, parsed once into :class:`StepperOptions`."""

from __future__ import annotations

import dataclasses

from mechhw.drivers import options as O
from mechhw.errors import InputError
from mechhw.firmware import protocol as P


@dataclasses.dataclass(frozen=True)
class StepperOptions(O.MotorLine):
    """Options of the stepper driver (units in the names; None = derived, see each).

    ``index``: HOME seeks the index sensor (else the crank is at zero where it stands).
    ``keepalive_s`` 0 never pings, so the firmware watchdog trips while the caller is idle.
    ``home_rpm`` None: min(30, max_rpm). ``tolerance_us``: step timing tolerance of the
    segment fit. ``reply_timeout_ms`` None: 50 ms + wire time. ``lead_s``: least time from
    queuing to the first step. ``open_timeout_s``: how long to wait for the first answer
    (a real Uno's bootloader listens ~1 s after the port opens). ``sim_*``: the simulated
    crank (``port = "sim"``): start phase and index sensor width, crank revs.
    """

    steps_per_rev: int = 200
    microsteps: int = 16
    index: bool = False
    watchdog_ms: int = P.WATCHDOG_DEFAULT_MS
    keepalive_s: float = 0.2
    home_rpm: float | None = None
    tolerance_us: float = 25.0
    reply_timeout_ms: float | None = None
    retries: int = 6
    lead_s: float = 0.15
    open_timeout_s: float = 2.5
    sim_crank_start: float = 0.25
    sim_index_width: float = 0.005

    def check(self, source: str) -> None:
        O.MotorLine.check(self, source)
        for key in ("steps_per_rev", "microsteps"):
            if getattr(self, key) < 1:
                raise InputError(source, f"options.{key}", f"must be >= 1, got {getattr(self, key)}")
        if not 1 <= self.watchdog_ms <= P.WATCHDOG_MAX_MS:
            raise InputError(source, "options.watchdog_ms", f"must be 1..{P.WATCHDOG_MAX_MS}, got {self.watchdog_ms}")
        for key in ("keepalive_s", "retries", "lead_s", "open_timeout_s", "tolerance_us"):
            if getattr(self, key) < 0:
                raise InputError(source, f"options.{key}", "must not be negative")
        for key in ("home_rpm", "reply_timeout_ms"):
            v = getattr(self, key)
            if v is not None and not v > 0:
                raise InputError(source, f"options.{key}", f"must be > 0, got {v}")
        if not 0 < self.sim_index_width < 1:
            raise InputError(source, "options.sim_index_width", "must be between 0 and 1 crank rev")

    @property
    def steps_per_motor_rev(self) -> int:
        """Microsteps per motor revolution."""
        return self.steps_per_rev * self.microsteps


def parse_options(options: dict | None, source: str) -> StepperOptions:
    """Validate a stepper ``[options]`` table (InputError naming ``options.<key>``)."""
    return O.parse(StepperOptions, options, source)
