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


def _synced(clock0: int = 0x10000000, n: int = 12, dt: float = 0.05) -> ClockSync:
    """A ClockSync fed ``n`` exact samples of a 16 MHz clock ``dt`` s apart (host from 10 s)."""
    cs = ClockSync()
    for k in range(n):
        cs.add(10.0 + dt * k, (clock0 + k * int(dt * P.TICK_HZ)) & 0xFFFFFFFF)
    return cs


def test_a_clock_that_stood_still_is_behind_and_re_anchors_exactly():
    cs = _synced()
    host_last, c_last = cs.t[-1], cs.c[-1]
    # the simulator was starved: 0.7 s of host time, only 0.1 s of MCU time
    host, raw = host_last + 0.7, (c_last + int(0.1 * P.TICK_HZ)) & 0xFFFFFFFF
    chk = cs.check(host, raw, slack_s=0.002)
    assert chk.kind == "behind" and not chk.fault
    assert chk.miss_s == pytest.approx(-0.6, abs=1e-9) and chk.since_last_s == pytest.approx(0.1, abs=1e-9)
    cs.reanchor(host, raw)
    assert cs.reanchors == 1 and cs.reanchored_s == pytest.approx(0.6, abs=1e-9)
    # from here the fit maps host time to the clock that runs on from the new anchor
    assert cs.mcu_at(host + 0.3) == pytest.approx(c_last + 0.4 * P.TICK_HZ, abs=1)
    assert cs.check(host + 0.3, (c_last + int(0.4 * P.TICK_HZ)) & 0xFFFFFFFF).kind == "ok"


def test_a_lag_within_the_jump_bound_is_absorbed_not_re_anchored():
    cs = _synced()
    host, raw = cs.t[-1] + 0.3, (cs.c[-1] + int(0.1 * P.TICK_HZ)) & 0xFFFFFFFF  # 0.2 s late < 0.25 s
    assert cs.check(host, raw).kind == "ok"


def test_a_clock_behind_across_its_wrap_is_still_monotone():
    cs = _synced(clock0=0xFFFFFFFF - int(0.6 * P.TICK_HZ))  # wraps 0.05 s after the last sample
    c_last = cs.c[-1]
    host, raw = cs.t[-1] + 1.0, (c_last + int(0.2 * P.TICK_HZ)) & 0xFFFFFFFF  # past the wrap, 0.8 s late
    assert raw < cs._last_raw
    chk = cs.check(host, raw)
    assert chk.kind == "behind" and chk.since_last_s == pytest.approx(0.2, abs=1e-9)
    assert cs.reanchor(host, raw) == c_last + int(0.2 * P.TICK_HZ)


def test_a_clock_that_restarted_is_a_fault_from_below_and_above_two_to_the_31():
    # below 2^31 a restart near 0 goes backwards
    cs = _synced(clock0=0x10000000)
    chk = cs.check(cs.t[-1] + 0.05, int(0.01 * P.TICK_HZ))
    assert chk.kind == "backwards" and chk.fault and chk.since_last_s == pytest.approx(-0x10000000 / P.TICK_HZ
                                                                                        - 0.55 + 0.01, abs=1e-6)
    # above it, a restart reads as a wrap: far ahead of the prediction
    cs = _synced(clock0=0xC0000000)
    chk = cs.check(cs.t[-1] + 0.05, int(0.01 * P.TICK_HZ))
    assert chk.kind == "ahead" and chk.fault
    assert chk.miss_s == pytest.approx(((1 << 32) + 0.01 * P.TICK_HZ - (0xC0000000 + 12 * 0.05 * P.TICK_HZ))
                                       / P.TICK_HZ, abs=1e-6)


def _fake_driver(monkeypatch, clock0: int):
    from mechhw.drivers.stepper import driver as D
    from mechhw.drivers.stepper import link as L
    from tests.fakes.stepper_fixtures import FakeController, FakeTime

    clock = FakeTime()
    monkeypatch.setattr(D, "time", clock)
    monkeypatch.setattr(L, "time", clock)
    fake = FakeController(clock, clock0=clock0)
    cfg = DeviceConfig(name="fake-stepper", kind="stepper", port="none", baud=250000, ratio=1.0, direction=1,
                       zero_offset=0.0, max_rpm=120.0, max_accel=4.0, telemetry_hz=50.0,
                       options={"steps_per_rev": 200, "microsteps": 16, "keepalive_s": 0})
    return StepperDriver(cfg, transport=fake, move_profile=move_profile), fake, clock


def test_driver_re_anchors_a_starved_controller_and_counts_it_in_last_run(monkeypatch):
    from mechhw.drivers.stepper import driver as D

    drv, fake, clock = _fake_driver(monkeypatch, 0x10000000)
    try:
        drv.enable()
        clock.advance(0.3)
        drv.telemetry()
        fake.lag_s += 0.6  # the controller's clock stood still for 0.6 s of the next 0.7 s
        clock.advance(0.7)
        drv.telemetry()  # no fault
        assert drv.sync.reanchors == 1 and drv.sync.reanchored_s == pytest.approx(0.6, abs=0.01)
        # a move during which the controller is starved once more
        stalled = []
        real_sleep = clock.sleep

        def sleep(s):
            real_sleep(s)
            if not stalled and fake.position + fake._played(fake.mcu())[0] > 800:
                stalled.append(fake.mcu())
                fake.lag_s += 0.5
                clock.advance(0.6)

        monkeypatch.setattr(D.time, "sleep", sleep)
        drv.move_to(1.0, 1.0)
        assert stalled
        assert drv.last_run["clock_reanchors"] == 1 and drv.last_run["clock_lag_s"] == pytest.approx(0.5, abs=0.02)
        assert drv.last_run["final_steps"] == 3200 and drv.telemetry().extra["position_steps"] == 3200
    finally:
        drv.close()


@pytest.mark.parametrize("clock0", [0x10000000, 0xC0000000])
def test_driver_faults_on_a_controller_clock_that_restarted(monkeypatch, clock0):
    from mechhw.errors import DeviceFault

    drv, fake, clock = _fake_driver(monkeypatch, clock0)
    try:
        drv.enable()
        clock.advance(0.3)
        drv.telemetry()
        fake.restart()  # same session (the link cannot tell): only the clock says so
        clock.advance(0.05)
        with pytest.raises(DeviceFault, match=r"fake-stepper: controller clock (went back|jumped ahead) by .* reset"):
            drv.telemetry()
        assert drv.sync.reanchors == 0
    finally:
        drv.close()
