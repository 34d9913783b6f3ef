"""Host-side planning and clock sync of the stepper driver, against closed forms."""

import numpy as np
import pytest

from mechhw.drivers.base import DeviceConfig
from mechhw.drivers.stepper import ClockSync, Link, StepperDriver, StepperOptions, compress, step_times
from mechhw.jobs.drive import move_profile
from mechhw.firmware import protocol as P


def replay(segs, prev=0):
    """Step ticks the firmware would produce (its own recurrence, written independently)."""
    out, t = [], prev
    for s in segs:
        iv = s.interval
        for _ in range(s.count):
            t += iv
            out.append(t)
            iv += s.add
    return np.array(out, dtype=np.int64)


def test_step_times_constant_speed_closed_form():
    t = np.array([0.0, 1.0])
    u = np.array([0.0, 100.0])  # 100 microsteps in 1 s
    times, dirs = step_times(t, u)
    assert len(times) == 100 and np.all(dirs == 1)
    np.testing.assert_allclose(times, (np.arange(100) + 0.5) / 100)


def test_step_times_reversal_returns_home():
    t = np.linspace(0, 2, 201)
    u = 40.0 * np.sin(np.pi * t)  # out to +40, back through 0 to -40, back to 0
    times, dirs = step_times(t, u)
    assert dirs.sum() == 0 and (dirs == 1).sum() == 80
    assert np.all(np.diff(times) >= 0)


@pytest.mark.parametrize("shape", ["const", "accel", "sine"])
def test_compress_reproduces_times_within_tolerance(shape):
    t = np.linspace(0, 2, 401)
    u = {"const": 3200 * t, "accel": 800 * t**2, "sine": 900 * np.sin(2 * np.pi * t)}[shape]
    times, dirs = step_times(t, u)
    ticks = np.round(times * P.TICK_HZ).astype(np.int64)
    segs = compress(ticks, dirs, prev=0, tol=400)
    got = replay(segs)
    assert len(got) == len(ticks)
    assert np.max(np.abs(got - ticks)) <= 400
    assert sum(s.count * s.direction for s in segs) == int(dirs.sum())
    assert all(s.interval >= P.MIN_INTERVAL and s.interval + s.add * (s.count - 1) >= P.MIN_INTERVAL for s in segs)
    if shape == "const":
        assert len(segs) <= 4  # constant speed needs no more than a handful
    if shape == "accel":
        # constant acceleration has linearly shrinking intervals: few segments with add != 0
        assert len(segs) < len(ticks) / 50


def test_compress_enforces_min_interval():
    ticks = np.array([1000, 1001, 1002, 5000], dtype=np.int64)
    segs = compress(ticks, np.ones(4, dtype=np.int8), prev=0)
    got = replay(segs)
    assert np.all(np.diff(np.concatenate(([0], got))) >= P.MIN_INTERVAL)


def test_move_profile_is_the_design_trapezoid_within_limits():
    """The stepper's move_to plays the design's rest-to-rest trapezoid (closed-form duration)."""
    t, x = move_profile(2.0, 1.0, 4.0)
    v = np.diff(x) / np.diff(t)
    assert x[0] == 0 and x[-1] == 2.0
    assert v.max() <= 1.0 + 1e-6
    assert t[-1] == pytest.approx(2.0 / 1.0 + 1.0 / 4.0, rel=1e-6)  # d/v + v/a
    t, x = move_profile(-0.01, 1.0, 4.0)  # triangle
    assert x[-1] == -0.01 and t[-1] == pytest.approx(2 * np.sqrt(0.01 / 4.0))


def test_clock_sync_recovers_rate_and_offset_across_a_wrap():
    cs = ClockSync()
    true_f, off = 16_000_800.0, 4_294_000_000.0  # 50 ppm fast, wraps after ~60 ms
    rng = np.random.default_rng(1)
    for k in range(30):
        h = 100.0 + 0.05 * k
        raw = int(off + true_f * (h - 100.0) + rng.normal(0, 200)) & 0xFFFFFFFF
        cs.add(h, raw)
    assert cs.freq == pytest.approx(true_f, rel=2e-5)
    assert cs.mcu_at(101.0) == pytest.approx(off + true_f * 1.0, abs=2000)


def test_unit_conversions_use_ratio_direction_and_offset():
    cfg = DeviceConfig(name="x", kind="stepper", port="none", baud=250000, ratio=3.0, direction=-1,
                       zero_offset=0.25, options={"steps_per_rev": 200, "microsteps": 8})
    drv = StepperDriver.__new__(StepperDriver)  # conversions only: no port, no thread
    drv.config = cfg
    drv.steps_per_motor_rev = StepperOptions(steps_per_rev=200, microsteps=8).steps_per_motor_rev
    assert drv.steps_per_motor_rev == 1600
    assert drv.crank_to_steps(0.0) == pytest.approx(-0.25 * 3 * 1600)
    for crank in (-1.3, 0.0, 0.7, 12.25):
        assert drv.steps_to_crank(drv.crank_to_steps(crank)) == pytest.approx(crank)
        assert drv.steps_to_crank(drv.crank_to_steps(crank)) == pytest.approx(
            cfg.motor_to_crank(drv.crank_to_steps(crank) / 1600))


class _DeafPort:
    """A port that never answers (counts what is written)."""

    def __init__(self):
        self.writes = 0

    in_waiting = 0

    def write(self, data):
        self.writes += 1
        return len(data)

    def read(self, n=1):
        return b""


def test_link_timeout_backs_off_and_follows_measured_round_trips():
    link = Link(_DeafPort(), "x", reply_timeout=0.01, retries=3)
    assert [link.wait_s(k) for k in range(4)] == [0.01, 0.02, 0.04, 0.04]
    for _ in range(50):  # a slow host: every exchange takes 30 ms
        link._sample_rtt(0.030)
    assert link.srtt == pytest.approx(0.030) and link.rttvar < 1e-4
    assert link.wait_s(0) == pytest.approx(0.030 + 4 * link.rttvar)
    link.srtt, link.rttvar = 0.001, 0.0  # a fast one never goes below the configured least wait
    assert link.wait_s(0) == 0.01


def test_link_gives_up_after_retries_naming_the_total_wait():
    from mechhw.errors import DeviceTimeout
    from mechhw.firmware import protocol as P

    port = _DeafPort()
    link = Link(port, "deaf", reply_timeout=0.002, retries=2)  # waits 2 + 4 + 8 ms
    with pytest.raises(DeviceTimeout, match=r"deaf: no valid reply to command 0x.. after 3 tries in 14 ms"):
        link.transact(P.req_status())
    assert port.writes == 3


class _EchoPort:
    """Answers every request at once with an OK reply of the same seq (a perfect controller)."""

    def __init__(self, clock):
        self.clock = clock
        self.buf = bytearray()
        self.writes = 0

    @property
    def in_waiting(self):
        return len(self.buf)

    def write(self, data):
        from mechhw.firmware import protocol as P

        self.writes += 1
        frame = data[1:] if data[0] == P.SYNC else data
        self.buf += P.encode_frame(frame[1], bytes((P.RSP_OK, 0, 42)))
        self.clock.stall_after_next(1.0)  # the host is descheduled right after this write
        return len(data)

    def read(self, n=1):
        out, self.buf[:] = bytes(self.buf[:n]), self.buf[n:]
        return out


class _StallingClock:
    """time.monotonic with a stall: the call after ``stall_after_next`` jumps ahead."""

    def __init__(self):
        import time

        self._real = time.monotonic
        self.extra = 0.0
        self._armed = None

    def stall_after_next(self, seconds):
        self._armed = [1, seconds]

    def monotonic(self):
        if self._armed is not None:
            if self._armed[0] == 0:
                self.extra += self._armed[1]
                self._armed = None
            else:
                self._armed[0] -= 1
        return self._real() + self.extra


def test_link_takes_a_waiting_reply_after_the_host_stalled_past_its_deadline(monkeypatch):
    import types

    from mechhw.drivers.stepper import link as L

    clock = _StallingClock()
    monkeypatch.setattr(L, "time", types.SimpleNamespace(monotonic=clock.monotonic))
    port = _EchoPort(clock)
    link = Link(port, "x", reply_timeout=0.01, retries=3)
    code, data = link.transact(P.req_status())
    # the reply was in the buffer when the stalled host looked again: no timeout, no resend
    assert (code, data) == (P.RSP_OK, bytes((42,)))
    assert port.writes == 1 and link.timeouts == 0 and link.retransmits == 0
