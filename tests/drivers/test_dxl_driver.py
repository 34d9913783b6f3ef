"""DynamixelDriver (real dynamixel-sdk) against the simulated servo, with injected faults.

Motion tests run driver and simulator on one ``VirtualClock`` (``port = "sim"``: the SDK's
bytes answered in the driver's thread, in simulated time), so their results do not depend
on how busy the machine is. Transport-fault tests go through a pty and a fault proxy in
real time, as a real adapter would.
"""

import csv
import types
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from mechhw.drivers import open_driver  # noqa: E402
from mechhw.drivers.base import DeviceConfig, VirtualClock  # noqa: E402
from mechhw.drivers.dynamixel import DynamixelDriver, PositionUnwrapper  # noqa: E402
from mechhw.drivers.sim.dxl_server import start_sim  # noqa: E402
from mechhw.drivers.sim.motor import constant_load  # noqa: E402
from mechhw.errors import DeviceError, DeviceFault, DeviceTimeout, InputError, PortLost  # noqa: E402
from mechhw.files.device import config_from_dict, load_device_config  # noqa: E402
from tests.fakes.dxl_proxy import DxlFaultProxy  # noqa: E402
from tests.fakes.load import load_factor  # noqa: E402

TOL_REV = 0.5 / 360.0
ROOT = Path(__file__).resolve().parents[2]


def sim_config(**kw) -> DeviceConfig:
    # retries 5 (timeouts doubling from 3.3 ms, ~0.4 s in all): the real-time tests through a
    # pty share a busy machine that can stall a thread for 100+ ms; the faults they inject
    # are far beyond that
    opts = {"id": 1, "model": "XM430-W350", "retries": 5}
    opts.update(kw.pop("options", {}))
    base = dict(name="sim-test", kind="dynamixel", port="sim", baud=1_000_000, max_rpm=40.0, max_accel=2.0,
                telemetry_hz=100.0, options=opts)
    base.update(kw)
    return DeviceConfig(**base)


def ramp_schedule(v=0.5, a=1.0, duration=3.0, start=0.0, dt=0.001):
    """Crank phase (rev) vs time (s): accelerate at a to v, then constant speed."""
    t = np.arange(0.0, duration + dt / 2, dt)
    vel = np.minimum(a * t, v)
    phase = start + np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t))])
    return types.SimpleNamespace(time_s=t, phase=phase)


def tracking_error_rev(samples, sched):
    """Schedule phase at each sample's measurement instant minus the measured phase."""
    t_rel = np.array([t for t, _, _ in samples])
    t_meas = np.array([s.time_s for _, _, s in samples])
    offset = np.median(t_meas - t_rel)  # run start on the monotonic clock (loop start)
    want = np.interp(t_meas - offset, sched.time_s, sched.phase)
    return want - np.array([s.phase for _, _, s in samples])


def virtual_driver(**kw) -> DynamixelDriver:
    """A driver on the in-process simulator, both in simulated time."""
    return DynamixelDriver(sim_config(**kw), clock=VirtualClock())


@pytest.fixture
def sim_driver():
    d = virtual_driver()
    yield d
    d.close()


@pytest.fixture
def proxied():
    """Driver -> fault proxy -> simulator, so bytes can be dropped or the port pulled."""
    srv = start_sim("XM430-W350", ids=(1,))
    proxy = DxlFaultProxy(srv.port)
    # simulator and proxy are threads of this process, in real time: on a loaded machine
    # they answer later, so the reply timeout's margin (3 ms idle) scales with the load;
    # every injected fault below is still far beyond it
    margin_ms = 3.0 * load_factor()
    d = DynamixelDriver(sim_config(port=proxy.port, options={"timeout_margin_ms": margin_ms}))
    yield d, proxy, srv
    d.close()
    proxy.close()
    srv.close()


# ----- device files ----------------------------------------------------------------------
def test_bundled_device_files_load():
    for name in ("sim-xm430", "xm430-usb"):
        cfg = load_device_config(ROOT / f"configs/devices/{name}.toml")
        assert cfg.kind == "dynamixel" and cfg.baud == 1_000_000 and cfg.options["model"] == "XM430-W350"


GOOD = dict(format=1, name="x", kind="dynamixel", port="sim", baud=1_000_000)


@pytest.mark.parametrize("change,field", [
    ({"name": None}, "name"),
    ({"baud": "fast"}, "baud"),
    ({"kind": "servo"}, "kind"),
    ({"ratio": 0.0}, "ratio"),
    ({"direction": 2}, "direction"),
    ({"direction": 1.0}, "direction"),
    ({"format": 2}, "format"),
    ({"colour": "red"}, "colour"),
    ({"max_rpm": -1.0}, "max_rpm"),
    ({"options": {"id": 300}}, "options.id"),
    ({"options": {"speed": 3}}, "options.speed"),
    ({"options": {"model": "AX-12"}}, "options.model"),
    ({"options": {"torque_constant": "1.8"}}, "options.torque_constant"),
])
def test_device_file_errors_name_the_field(change, field):
    data = dict(GOOD)
    for k, v in change.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    with pytest.raises(InputError) as e:
        config_from_dict(data, "dev.toml")
    assert e.value.field == field and e.value.file == "dev.toml"
    assert str(e.value).startswith(f"dev.toml: {field}: ")


def test_load_device_config_reports_toml_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("format = 1\nname = \n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_device_config(p)
    p.write_text('format = 1\nname = "a"\nkind = "dynamixel"\nport = "sim"\nbaud = 1000000\nratio = 0\n')
    with pytest.raises(InputError, match="ratio"):
        load_device_config(p)


def test_max_rpm_beyond_velocity_limit_is_refused():
    with pytest.raises(InputError, match="Velocity Limit"):
        DynamixelDriver(sim_config(max_rpm=60.0))


# ----- basics ---------------------------------------------------------------------------------
def test_timeout_is_computed_from_baud():
    # the hardware default margin (3 ms); the in-process simulator alone gets 20 ms
    with DynamixelDriver(sim_config(options={"timeout_margin_ms": 3})) as d:
        port = d.port
        port.setPacketTimeout(21)  # the 10-byte block read
        assert port.packet_timeout < 5.0  # ms; the stock SDK waits 2 x 16 + 2 ms + wire time
        assert port.packet_timeout > (21 * 10 / 1e6) * 1000
    with DynamixelDriver(sim_config()) as d:
        d.port.setPacketTimeout(21)
        assert 20.0 < d.port.packet_timeout < 25.0


def test_open_sets_return_delay_zero_and_velocity_mode(sim_driver):
    servo = sim_driver.sim.servos[0]
    assert servo.get("Return Delay Time") == 0
    assert servo.get("Operating Mode") == 1
    assert servo.get("Profile Acceleration") > 0
    s = sim_driver.telemetry()
    assert s.voltage_V == pytest.approx(12.0) and s.temperature_C == pytest.approx(25.0)
    assert s.errors == () and s.extra["hw_error"] == 0


def test_open_bad_port_is_port_lost():
    with pytest.raises(PortLost, match="sim-test"):
        DynamixelDriver(sim_config(port="/dev/does-not-exist"))


def test_wrong_model_is_reported():
    with start_sim("XL430-W250", ids=(1,)) as srv:
        with pytest.raises(DeviceError, match="1060.*XL430-W250.*XM430-W350"):
            DynamixelDriver(sim_config(port=srv.port))


def test_close_twice_is_safe(sim_driver):
    sim_driver.close()
    sim_driver.close()
    with pytest.raises(DeviceError):
        sim_driver.telemetry()


def test_unwrapper_is_continuous_over_counter_wrap_and_reboot():
    u = PositionUnwrapper(4096)
    assert u.update(0x7FFFFFF0) == 0x7FFFFFF0
    assert u.update(0x80000010 & 0xFFFFFFFF) == 0x7FFFFFF0 + 0x20  # signed 32-bit wrap
    u = PositionUnwrapper(4096)
    u.update(3 * 4096 + 100)
    assert u.rebase(130) == 3 * 4096 + 130  # reboot: counter restarts within one turn


# ----- motion -----------------------------------------------------------------------------------
def true_tracking_error_rev(servo, samples, sched, t_from=0.0):
    """Schedule minus the simulated crank's physical phase, on the simulator's own time line.

    Ground truth from the servo model (not from the driver's samples), so a host stall
    that delays one sample cannot fake an error, and one that really lets the crank
    drift is counted in full.
    """
    t_rel = np.array([t for t, _, _ in samples])
    t_meas = np.array([s.time_s for _, _, s in samples])
    t0 = np.median(t_meas - t_rel)
    hist = np.array(servo.history)
    keep = (hist[:, 0] >= t0 + t_from) & (hist[:, 0] <= t0 + sched.time_s[-1])
    t, theta = hist[keep, 0], hist[keep, 1]
    crank = (theta - servo.pos_offset) / (2 * np.pi)  # ratio 1, direction +1, no reboot
    return np.interp(t - t0, sched.time_s, sched.phase) - crank


def test_follows_30_rpm_schedule(sim_driver, tmp_path):
    servo = sim_driver.sim.servos[0]
    start = sim_driver.telemetry().phase
    sched = ramp_schedule(v=0.5, a=1.0, duration=3.0, start=start)
    log = tmp_path / "run.csv"
    servo.history = []
    samples = sim_driver.run_schedule(sched, log_path=log)
    # at 30 rpm (from 1.0 s on; the ramp ends at 0.5 s): the brief's <= 0.5 deg RMS
    err = true_tracking_error_rev(servo, samples, sched, t_from=1.0)
    assert len(err) >= 2.0 * 100  # the physics advanced at least once per 10 ms tick
    rms_deg = float(np.sqrt(np.mean(err**2)) * 360)
    assert rms_deg <= 0.5, f"RMS phase error at 30 rpm {rms_deg:.3f} deg"
    # whole run including the 1 rev/s^2 ramp
    whole = true_tracking_error_rev(servo, samples, sched)
    assert float(np.median(np.abs(whole)) * 360) <= 0.25
    # the driver's own view (schedule at each sampling instant - measured) agrees
    seen = tracking_error_rev(samples, sched)
    assert float(np.median(np.abs(seen)) * 360) <= 0.25
    assert len(samples) >= 3.0 * 100  # every 10 ms tick of the 3 s, in simulated time
    assert samples[-1][2].velocity_rps == pytest.approx(0.5, abs=0.02)
    rows = list(csv.DictReader(open(log)))
    assert len(rows) == len(samples)
    assert set(DynamixelDriver.extra_columns) <= set(rows[0])
    assert float(rows[-1]["phase_meas"]) == pytest.approx(samples[-1][2].phase, abs=1e-6)
    # run over: stopped and the watchdog disarmed
    servo = sim_driver.sim.servos[0]
    assert abs(servo.get("Present Velocity")) <= 1 and servo.get("Bus Watchdog") == 0


def _busy_host(k: int) -> None:
    """CPU work standing in for a stalled host (no clock involved): about k ms here."""
    sum(i * i for i in range(20_000 * k))


def test_simulated_time_does_not_depend_on_how_busy_the_host_is():
    """On a VirtualClock the host's stalls cost no simulated time: the same schedule run with
    the host busy between ticks gives the very same samples, bit for bit."""
    runs = []
    for busy in (False, True):
        d = virtual_driver()
        try:
            sched = ramp_schedule(v=0.5, a=1.0, duration=1.0, start=d.telemetry().phase)
            stall = (lambda t, s: _busy_host(3)) if busy else None
            runs.append([(t, c, s.time_s, s.phase, s.velocity_rps, s.torque_Nm)
                         for t, c, s in d.run_schedule(sched, on_sample=stall)])
        finally:
            d.close()
    assert len(runs[0]) == 101  # every 10 ms tick of the 1 s, both ends included
    assert runs[0] == runs[1]


def test_move_to_and_home(sim_driver):
    sim_driver.move_to(0.3, 0.5)
    assert sim_driver.telemetry().phase == pytest.approx(0.3, abs=2 * TOL_REV)
    sim_driver.move_to(1.2, 0.5)
    sim_driver.home()  # nearest whole turn (1.0) becomes phase 0
    assert sim_driver.telemetry().phase == pytest.approx(0.0, abs=2 * TOL_REV)


def test_direction_and_ratio_map_to_the_servo():
    d = virtual_driver(ratio=2.0, direction=-1, max_rpm=20.0)
    try:
        d.move_to(0.25, 0.25)
        servo = d.sim.servos[0]
        # crank +0.25 rev = servo -0.5 rev
        assert servo.get("Present Position") == pytest.approx(-2048, abs=12)
        assert d.telemetry().phase == pytest.approx(0.25, abs=2 * TOL_REV)
    finally:
        d.close()


def test_overload_is_a_device_fault_with_torque_off_and_log_kept(tmp_path):
    d = virtual_driver(options={"sim_overload_s": 0.3})
    servo = d.sim.servos[0]
    jam = {}
    sampled = []

    def jam_it(t, s):
        sampled.append(s.time_s)  # sampling instants, on the clock the simulator runs on
        if t > 0.5 and not jam:
            with servo.lock:
                # the jam acts from the servo's own time on (its physics is stepped up to the
                # last request or sleep); the leaky overload timer may hold some time already
                jam["t"], jam["held"] = servo.t, servo.overload.acc
                jam_at = s.phase
                servo.set_load(lambda ph, sp: 2000.0 * (ph - jam_at))  # crank jammed: a stiff stop

    log = tmp_path / "fault.csv"
    try:
        with pytest.raises(DeviceFault) as e:
            d.run_schedule(ramp_schedule(duration=4.0), log_path=log, on_sample=jam_it)
        assert "overload" in str(e.value) and str(e.value).startswith("sim-test: ")
        assert not servo.torque_on
        rows = list(csv.DictReader(open(log)))
        assert len(rows) == len(sampled) >= 50
        # overload needs 0.3 s of torque above the limit, less what the timer held at the jam,
        # in the servo's time (plus the time the torque takes to rise past the limit). The fault
        # surfaces on the read after the trip, so the last row precedes the earliest trip by at
        # most one sampling interval (10 ms)
        held = jam["held"]
        assert held < 0.3
        earliest = jam["t"] + (0.3 - held)
        tick = max(0.015, max(np.diff(sampled[-6:])) + 0.005)
        assert earliest - tick <= sampled[-1] <= earliest + 1.5, (jam, sampled[-1] - earliest, np.diff(sampled[-6:]))
        assert any("overload" in msg for msg in d.hardware_error())
        with pytest.raises(DeviceFault, match="reboot"):
            d.enable()
        phase_before = settled_phase(d)
        d.reboot()
        assert d.hardware_error() == []
        assert d.telemetry().phase == pytest.approx(phase_before, abs=2 / 4096)
        d.enable()
        assert servo.torque_on
    finally:
        d.close()


def settled_phase(d, timeout=3.0):
    """Crank phase once 6 readings over 100 ms (on the driver's clock) agree to one encoder tick."""
    deadline = d.clock.now() + timeout
    window = []
    while d.clock.now() < deadline:
        window = (window + [d.telemetry().phase])[-6:]
        if len(window) == 6 and max(window) - min(window) < 1 / 4096:
            return window[-1]
        d.clock.sleep(0.02)
    raise AssertionError("crank did not come to rest")


# ----- injected transport faults ----------------------------------------------------------------------
@pytest.mark.parametrize("fault", ["drop_replies", "drop_bytes", "corrupt_replies"])
def test_lost_or_damaged_reply_is_retried(proxied, fault):
    d, proxy, srv = proxied
    before = d.retry_count
    getattr(proxy, fault)()
    s = d.telemetry()
    assert d.retry_count >= before + 1
    assert proxy.faults_done == 1
    assert s.phase == pytest.approx(d._crank_phase(srv.servos[0].get("Present Position")), abs=1e-9)


def test_stale_reply_of_other_length_is_skipped(proxied):
    """A late 77-byte reply to an earlier READ must not be taken as the 10-byte block."""
    d, proxy, srv = proxied
    from mechhw.drivers.dynamixel import protocol as P

    srv.servos[0].theta = 1.234  # somewhere recognisable
    for _ in range(3):  # a retry (loaded host) would flush the injected packet unread
        before = d.retry_count
        proxy.inject_before_reply(P.build_status(1, 0, bytes(range(77))))
        s = d.telemetry()
        if d.retry_count == before:
            break
    assert d.stale_replies >= 1
    assert s.phase == pytest.approx(d._crank_phase(srv.servos[0].get("Present Position")), abs=1e-9)


def test_late_reply_past_timeout_is_retried(proxied):
    d, proxy, srv = proxied
    d.telemetry()  # any late reply of an earlier retry is in by now: the delay hits this read's
    d._call(d._clear_port)
    proxy.delay_replies(0.15)  # far past the first timeout (3.3 ms at 1 Mbps, x the load, <= 27 ms)
    before = d.retry_count
    d.telemetry()
    assert d.retry_count >= before + 1


def test_silent_servo_is_device_timeout(proxied):
    d, proxy, srv = proxied
    proxy.drop_replies(1000)
    with pytest.raises(DeviceTimeout, match="sim-test: .*no reply from ID 1"):
        d.telemetry()


def test_port_vanishing_mid_run_is_port_lost_and_watchdog_stops_servo(proxied):
    d, proxy, srv = proxied
    servo = srv.servos[0]

    def pull(t, s):
        if t > 0.4 and not proxy._vanished:
            proxy.vanish()

    with pytest.raises(PortLost, match="sim-test"):
        d.run_schedule(ramp_schedule(duration=3.0), on_sample=pull)
    # the host can no longer reach the servo; its bus watchdog (200 ms) stops it. Stop the
    # pty server's thread (nothing reaches the servo any more), then step its physics 0.5 s
    # on from its own last instant: no waiting, and the same however busy the host is
    srv.close()
    servo.advance(servo.t + 0.5)
    assert servo.get("Bus Watchdog") == 255
    assert abs(servo.get("Present Velocity")) <= 1


def test_watchdog_stops_servo_when_host_goes_silent():
    d = virtual_driver(options={"watchdog_ms": 100})
    servo = d.sim.servos[0]
    seen = {}

    def freeze(t, s):
        if t > 0.5 and "v" not in seen:
            seen["moving"] = servo.get("Present Velocity")
            d.clock.sleep(0.4)  # the host hangs (on the bus thread) for 0.4 s: nothing is sent
            seen["v"] = servo.get("Present Velocity")
            seen["wd"] = servo.get("Bus Watchdog")

    try:
        with pytest.raises(DeviceTimeout, match="watchdog"):
            d.run_schedule(ramp_schedule(duration=3.0), on_sample=freeze)
        assert seen["moving"] > 50
        assert seen["wd"] == 255 and abs(seen["v"]) <= 1
    finally:
        d.close()


def test_xl430_torque_from_present_load():
    d = virtual_driver(max_rpm=40.0, options={"model": "XL430-W250"})
    try:
        d.sim.servos[0].set_load(constant_load(0.5))
        d.run_schedule(ramp_schedule(duration=1.0))
        s = d.telemetry()
        assert s.current_A is None
        # holding against 0.5 N m of load (+ friction) after the stop
        assert s.torque_Nm == pytest.approx(0.5, abs=0.1)
    finally:
        d.close()


def test_open_driver_from_file():
    with open_driver(ROOT / "configs/devices/sim-xm430.toml") as d:
        assert isinstance(d, DynamixelDriver)
        assert d.telemetry().errors == ()
