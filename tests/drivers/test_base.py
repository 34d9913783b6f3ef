"""CrankDriver's streaming loop on an injected clock: exact tick times, no sleeping."""

import types

import numpy as np
import pytest

from mechhw.drivers.base import CrankDriver, DeviceConfig, Telemetry
from mechhw.errors import DeviceError


class ClockedDriver(CrankDriver):
    """A driver with no device: its time is a number that only _command and _sleep advance.

    ``costs[k]`` is how long the k-th command takes (s); everything else takes no time.
    dt and costs are powers of two, so every time below is exact in binary.
    """

    def __init__(self, costs=()):
        self.now = 0.0
        self.costs = list(costs)
        self.calls: list[str] = []
        self.commands: list[tuple[float, float]] = []
        self.phase = 0.0
        super().__init__(DeviceConfig(name="clocked", kind="test", port="none", baud=1, telemetry_hz=4.0))

    def _clock(self):
        return lambda: self.now

    def _sleep(self, seconds):
        assert seconds > 0
        self.now += seconds

    def _command(self, phase, velocity_rps):
        self.commands.append((self.now, phase))
        self.phase = phase
        self.now += self.costs.pop(0) if self.costs else 0.0

    def _poll(self):
        return Telemetry(time_s=self.now, phase=self.phase, velocity_rps=0.0)

    def _open(self):
        self.calls.append("open")

    def _close(self):
        self.calls.append("close")

    def _enable(self):
        self.calls.append("enable")

    def _disable(self):
        self.calls.append("disable")

    def _home(self):
        self.calls.append("home")

    def _move_to(self, phase, velocity_rps):
        self.phase = phase

    def _stop(self):
        self.calls.append("stop")

    def _emergency_stop(self):
        self.calls.append("estop")


def line(t_end, rps=1.0):
    t = np.linspace(0.0, t_end, 9)
    return types.SimpleNamespace(time_s=t, phase=rps * t)


def test_samples_sit_on_the_tick_grid_and_an_overrun_skips_ticks_without_a_burst():
    # dt = 0.25 s; command 3 takes 0.5625 s (2.25 ticks): the ticks at 0.75 and 1.0 are skipped
    d = ClockedDriver(costs=[0.0625, 0.0625, 0.0625, 0.5625])
    samples = d.run_schedule(line(2.0))
    assert [s[0] for s in samples] == [0.0, 0.25, 0.5, 0.75, 1.5, 1.75, 2.0]
    assert [s[1] for s in samples] == [0.0, 0.25, 0.5, 0.75, 1.5, 1.75, 2.0]  # phase = 1 rev/s * t
    assert [s[2].time_s for s in samples] == [0.0625, 0.3125, 0.5625, 1.3125, 1.5, 1.75, 2.0]
    assert d.calls[-1] == "stop"  # the end of a schedule is a controlled stop
    d.close()
    d.close()
    assert d.calls.count("close") == 1 and d.calls[-3:] == ["estop", "disable", "close"]
    with pytest.raises(DeviceError, match="clocked: driver is closed"):
        d.telemetry()


def test_emergency_stop_mid_run_cuts_power_at_the_next_tick():
    d = ClockedDriver()
    seen = []

    def on_sample(t, s):
        seen.append(t)
        if t == 0.5:
            d._estop_request.set()  # what emergency_stop() sets from another thread
            d._stop_request.set()

    samples = d.run_schedule(line(2.0), on_sample=on_sample)
    assert seen == [0.0, 0.25, 0.5] and len(samples) == 3
    assert d.calls[-2:] == ["estop", "disable"] and "stop" not in d.calls  # power off, no ramp
    d.close()
