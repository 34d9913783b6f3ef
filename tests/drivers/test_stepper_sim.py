"""StepperDriver against the real firmware under simavr.

The harness's pin-level counts (rising STEP edges while EN is low, timed in
simulated cycles) are the truth the driver's results are checked against.
"""

import csv
import threading
import time
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest
import serial

from mechhw.drivers.base import DeviceConfig
from mechhw.drivers.sim.stepper_sim import StepperSim
from mechhw.drivers.stepper import StepperDriver
from mechhw.errors import DeviceError, DeviceFault, PortLost
from mechhw.firmware import protocol as P
from mechhw.jobs.drive import move_profile
from mechhw.files.device import load_device_config, options_for
from tests.fakes.faulty_serial import FaultySerial
from tests.fakes.load import load_factor
from tests.fakes.stepper_fixtures import TICK, require_toolchain, wait_cycles

ROOT = Path(__file__).resolve().parents[2]
USTEPS = 200 * 16


def config(**options) -> DeviceConfig:
    # the firmware watchdog and the queuing lead are real-time allowances: scaled with the load
    f = load_factor()
    opts = {"steps_per_rev": 200, "microsteps": 16, "index": True, "watchdog_ms": int(500 * f), "lead_s": 0.15 * f}
    opts.update(options)
    return DeviceConfig(name="sim-stepper", kind="stepper", port="sim", baud=250000, ratio=1.0, direction=1,
                        zero_offset=0.0, max_rpm=120.0, max_accel=4.0, telemetry_hz=50.0, options=opts)


def schedule(t_end: float, rps: float, start: float = 0.0, n: int = 101):
    t = np.linspace(0.0, t_end, n)
    return types.SimpleNamespace(time_s=t, phase=start + rps * t)


@pytest.fixture
def drv():
    require_toolchain()
    d = StepperDriver(config(), move_profile=move_profile)
    yield d
    d.close()


def test_home_then_move_matches_the_pins(drv):
    drv.enable()
    drv.home()
    s = drv.sim.stats()
    assert s["crank_rev"] == pytest.approx(1.0, abs=1e-9)  # harness crank sits on the index edge
    assert drv.telemetry().phase == 0.0
    drv.move_to(0.5)
    s = drv.sim.stats()
    tel = drv.telemetry()
    # the ramp's segments fit the queue whole and went out six to a frame (the queue never had
    # fewer than six free)
    segs = drv.last_run["segments"]
    assert 40 < segs <= P.QUEUE_SIZE - P.SEGMENTS_PER_FRAME and drv.last_run["queue_frames"] == -(-segs // P.SEGMENTS_PER_FRAME)
    assert tel.phase == pytest.approx(0.5, abs=1e-9)
    assert tel.extra["position_steps"] == s["position"] - 2400 == USTEPS // 2
    assert s["crank_rev"] == pytest.approx(1.5, abs=1e-9)
    assert tel.extra["missed"] == 0


def test_timed_constant_speed_run(drv, tmp_path):
    drv.enable()
    drv.home()
    drv.sim.mark()
    log = tmp_path / "run.csv"
    samples = drv.run_schedule(schedule(2.0, 1.0), log_path=log)
    s = drv.sim.stats()
    assert s["w_position"] == s["w_steps"] == 2 * USTEPS  # exactly two crank turns of pins
    assert samples[-1][2].extra["position_steps"] == 2 * USTEPS
    rate = (s["w_steps"] - 1) * TICK / (s["w_last_cycle"] - s["w_first_cycle"])
    assert rate == pytest.approx(USTEPS * 1.0, rel=0.01)  # 1 rev/s, measured on the STEP pin
    rows = list(csv.DictReader(log.open()))
    assert len(rows) == len(samples) >= 80 / load_factor()  # ~50 Hz telemetry for 2 s (less when loaded)
    meas = np.array([float(r["phase_meas"]) for r in rows])
    cmd = np.array([float(r["phase_cmd"]) for r in rows])
    assert np.all(np.diff(meas) >= 0) and meas[-1] == pytest.approx(2.0)
    cut = max(1, len(rows) // 16)  # the cruise: without start-up and stop (~5 rows at 50 Hz)
    # the firmware's position follows the command (lag within one telemetry period at 1 rev/s)
    assert np.max(np.abs(meas[cut:-cut] - cmd[cut:-cut])) < 0.05
    vel = np.array([float(r["velocity_rps"]) for r in rows[2 * cut:-2 * cut]])
    assert np.median(vel) == pytest.approx(1.0, rel=0.05)
    assert rows[-1]["missed"] == "0"


def test_retransmission_through_a_lossy_link_keeps_the_exact_count():
    # This once failed about one full-suite run in two ("no valid reply to command 0x03 after
    # 13 tries"): the host's decoder hunted for 0x7E after damage, found one inside the reply,
    # and since every resend brings back the same cached reply, it stayed out of step with all
    # of them (tests/firmware/test_protocol_tables.py replays a reply captured then).
    require_toolchain()
    with StepperSim() as sim:
        raw = serial.serial_for_url(sim.port, baudrate=250000, timeout=0.002)
        # 0.4 % of bytes dropped and 0.4 % bit-flipped, both ways: about one
        # exchange in six is damaged somewhere
        lossy = FaultySerial(raw, drop=0.004, corrupt=0.004, seed=3)
        # a bad link gets more patience: retries, watchdog and lead are device-file options; on a
        # loaded machine the harness and this process get less CPU, so real-time allowances scale
        f = load_factor()
        d = StepperDriver(config(index=False, retries=12, watchdog_ms=int(2000 * f), lead_s=0.4 * f),
                          transport=lossy, move_profile=move_profile)
        try:
            d.enable()
            d.home()  # index = false: here is zero
            for target in (0.75, 0.25, 1.5):
                d.move_to(target)
            s = sim.stats()
            assert d.telemetry().extra["position_steps"] == s["position"] == int(1.5 * USTEPS)
            assert s["steps"] == int((0.75 + 0.5 + 1.25) * USTEPS)
            assert lossy.injected > 20 and d.link.retransmits > 10
        finally:
            d.close()
            raw.close()
        assert sim.stats()["enabled"] is False


def test_firmware_reset_mid_run_is_a_fault_and_leaves_the_motor_off(drv, tmp_path):
    drv.enable()
    drv.home()
    log = tmp_path / "run.csv"
    seen = []

    def reset_after_20(t, sample):  # on the driver's I/O thread, right after the 20th row
        seen.append(t)
        if len(seen) == 20:
            drv.sim.reset()

    with pytest.raises(DeviceFault) as e:
        drv.run_schedule(schedule(3.0, 1.0), log_path=log, on_sample=reset_after_20)
    assert "sim-stepper" in str(e.value) and "reset" in str(e.value)
    s1 = drv.sim.stats()
    time.sleep(0.2)
    s2 = drv.sim.stats()
    assert s1["resets"] == 1 and s2["enabled"] is False and s2["steps"] == s1["steps"]
    rows = list(csv.DictReader(log.open()))
    assert len(rows) == len(seen) == 20  # everything up to the fault is on disk, nothing after
    assert 0 < float(rows[-1]["phase_meas"]) < 3.0


def test_port_vanishing_is_port_lost(drv):
    drv.enable()
    timer = threading.Timer(0.5, drv.sim.kill)
    timer.start()
    with pytest.raises(PortLost) as e:
        drv.run_schedule(schedule(3.0, 1.0))
    timer.join()
    assert "sim-stepper" in str(e.value)


def test_host_silence_trips_the_firmware_watchdog():
    require_toolchain()
    with StepperDriver(config(keepalive_s=0), move_profile=move_profile) as d:
        d.enable()
        s0 = d.sim.stats()
        assert s0["enabled"] is True
        # wait in simulated time (on the harness's control channel, not the UART) for the
        # watchdog plus 50 ms from the last byte the driver sent: a starved harness lags, exactly
        s = wait_cycles(d.sim, s0["last_rx_cycle"] + (d.watchdog_ms + 50) * TICK // 1000)
        assert s["enabled"] is False and s["rx_bytes"] == s0["rx_bytes"]  # tripped by silence alone
        tel = d.telemetry()
        assert "watchdog" in tel.errors
        with pytest.raises(DeviceFault, match="watchdog"):
            d.move_to(0.5)
        d.enable()  # re-arming clears it
        assert d.telemetry().errors == ()


def test_keepalive_holds_an_idle_enabled_motor(drv):
    drv.enable()
    time.sleep(2 * drv.watchdog_ms / 1000)  # twice the watchdog: only the keepalive pings hold it
    assert drv.sim.stats()["enabled"] is True and drv.telemetry().errors == ()


def test_emergency_stop_from_another_thread_mid_run(drv):
    drv.enable()
    asked = []

    def estop_after_30(t, sample):  # ~0.6 s in: another thread pulls the stop
        if len(asked) == 0 and t > 0.6:
            asked.append(time.monotonic())
            threading.Thread(target=drv.emergency_stop).start()

    drv.run_schedule(schedule(4.0, 1.0), on_sample=estop_after_30)
    assert asked and time.monotonic() - asked[0] < 0.5 * load_factor()  # the run ends at its next tick
    s1 = drv.sim.stats()
    time.sleep(0.2)
    s2 = drv.sim.stats()
    assert s2["enabled"] is False and s2["steps"] == s1["steps"] < 2 * USTEPS
    # re-arm and move again
    drv.enable()
    here = drv.telemetry().phase
    drv.move_to(here + 0.25)
    assert drv.sim.stats()["position"] == s2["position"] + USTEPS // 4


def test_schedule_over_max_rpm_is_refused_before_moving(drv):
    drv.enable()
    with pytest.raises(DeviceError, match="max_rpm"):
        drv.run_schedule(schedule(1.0, 3.0))  # 180 rpm > 120
    assert drv.sim.stats()["steps"] == 0


def test_device_files_describe_a_stepper():
    for name, port in (("sim-stepper", "sim"), ("uno-stepper", "/dev/ttyACM0")):
        path = ROOT / "configs" / "devices" / f"{name}.toml"
        data = tomllib.loads(path.read_text())
        assert data["format"] == 1 and data["kind"] == "stepper" and data["port"] == port
        cfg = load_device_config(path)
        assert cfg.baud == 250000 and cfg.options["steps_per_rev"] * cfg.options["microsteps"] == USTEPS
        assert options_for(cfg).steps_per_motor_rev == USTEPS


def test_move_without_a_profile_is_refused_before_moving():
    require_toolchain()
    with StepperDriver(config()) as d:
        d.enable()
        with pytest.raises(DeviceError, match="move_to needs a move profile"):
            d.move_to(0.5)
        assert d.sim.stats()["steps"] == 0
