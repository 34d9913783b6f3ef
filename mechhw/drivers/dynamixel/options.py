"""``[options]`` of a dynamixel device file, parsed once into :class:`DynamixelOptions`."""

from __future__ import annotations

import dataclasses

from mechhw.drivers import options as O
from mechhw.drivers.dynamixel import table as T
from mechhw.errors import InputError

#: N m per A of an XM430-W350 at the output shaft: the start value before calibration
TORQUE_CONSTANT_NM_PER_A = 1.8


@dataclasses.dataclass(frozen=True)
class DynamixelOptions(O.MotorLine):
    """Options of the Dynamixel driver (units in the names; None = derived, see each).

    ``torque_constant`` A and ``torque_offset`` B: motor torque = A * I + B (N m/A, N m).
    ``lead_ms`` None: half a telemetry tick + 10 ms. ``usb_latency_ms`` None: read from
    sysfs. ``timeout_margin_ms`` None: 3, or 20 for ``port = "sim"``. ``load`` (sim only):
    a crank load file (torque CSV ``phase,torque_Nm`` or a design TOML), turned into the
    load by ``mechhw drive``/``bench`` (mechhw.jobs), never by the driver.
    """

    id: int = 1
    model: str = "XM430-W350"
    torque_constant: float = TORQUE_CONSTANT_NM_PER_A
    torque_offset: float = 0.0
    phase_gain: float = 15.0  # 1/s
    lead_ms: float | None = None
    watchdog_ms: float = 200.0  # bus watchdog during motion (20 ms units); 0 = off
    usb_latency_ms: float | None = None
    timeout_margin_ms: float | None = None
    retries: int = 3  # each retry doubles the timeout
    slow_every: int = 10  # ticks between READs of 70-146
    load: str | None = None
    sim_overload_s: float | None = None

    def check(self, source: str) -> None:
        O.MotorLine.check(self, source)
        if not 0 <= self.id <= 252:
            raise InputError(source, "options.id", f"Dynamixel ID must be 0..252, got {self.id}")
        if self.model not in T.MODELS:
            raise InputError(source, "options.model", f"unknown model {self.model!r}; known: {', '.join(T.MODELS)}")
        for key in ("phase_gain", "watchdog_ms", "retries", "slow_every"):
            if getattr(self, key) < 0:
                raise InputError(source, f"options.{key}", "must not be negative")
        if self.torque_constant <= 0:
            raise InputError(source, "options.torque_constant", "must be > 0 (N m per A)")
        if self.watchdog_ms > 127 * 20:
            raise InputError(source, "options.watchdog_ms", "at most 2540 ms (Bus Watchdog is 1..127 x 20 ms)")

    def lead_s(self, telemetry_hz: float) -> float:
        """Acceleration lead of the phase tracker (s)."""
        ms = self.lead_ms if self.lead_ms is not None else 0.5e3 / telemetry_hz + 10.0
        return ms / 1000.0

    def margin_s(self, sim: bool) -> float:
        """Reply-timeout margin (s): the in-process simulator shares the CPU, so it gets more."""
        ms = self.timeout_margin_ms if self.timeout_margin_ms is not None else (20.0 if sim else 3.0)
        return ms / 1000.0


def parse_options(options: dict | None, source: str) -> DynamixelOptions:
    """Validate a dynamixel ``[options]`` table (InputError naming ``options.<key>``)."""
    return O.parse(DynamixelOptions, options, source)
