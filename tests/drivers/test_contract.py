"""The CrankDriver contract, for every bundled simulated device file (configs/devices/sim-*.toml).

Open (as `mechhw drive` does: the design's load and move handed in), home or zero, run a
schedule, read telemetry, emergency-stop, close twice. Truth is the simulator's own state
(the servo model's registers, the harness's pin counts), not the driver's report.
"""

from pathlib import Path

import numpy as np
import pytest

from mechhw.design import schedule as sc
from mechhw.design.solver import simulate
from mechhw.drivers.base import VirtualClock
from mechhw.errors import DeviceError
from mechhw.files.assembly import load_assembly
from mechhw.files.device import load_device_config, options_for
from mechhw.jobs.drive import open_device

ROOT = Path(__file__).resolve().parents[2]
SIM_DEVICES = sorted((ROOT / "configs" / "devices").glob("sim-*.toml"))
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"


def test_there_are_simulated_devices_of_every_kind():
    kinds = {load_device_config(p).kind for p in SIM_DEVICES}
    assert kinds == {"dynamixel", "stepper"}


def _requirements(kind):
    if kind == "dynamixel":
        pytest.importorskip("dynamixel_sdk")
    else:
        from tests.fakes.stepper_fixtures import require_toolchain

        require_toolchain()


def _powered(drv) -> bool:
    """Motor power as the simulated device itself sees it."""
    if drv.config.kind == "dynamixel":
        return drv.sim.servos[0].torque_on
    return drv.sim.stats()["enabled"]


def _position_rev(drv) -> float:
    """Crank phase from the simulated device's own state (ratio 1, direction 1, no offset):
    the servo's Present Position register, or the harness's STEP-pin count since homing."""
    if drv.config.kind == "dynamixel":
        return drv.sim.servos[0].get("Present Position") / 4096
    return (drv.sim.stats()["position"] - drv.sim.home_position) / options_for(drv.config).steps_per_motor_rev


@pytest.mark.parametrize("path", SIM_DEVICES, ids=lambda p: p.stem)
def test_driver_contract(path):
    cfg = load_device_config(path)
    _requirements(cfg.kind)
    assert (cfg.ratio, cfg.direction, cfg.zero_offset) == (1.0, 1, 0.0)  # _position_rev assumes these
    traj = simulate(load_assembly(CRANK), steps=360)
    # the servo turns the crank's MuJoCo world in simulated time, its driver on the same clock;
    # the stepper's firmware runs in simavr, in real time, on its unloaded crank
    servo = cfg.kind == "dynamixel"
    drv = open_device(cfg, CRANK if servo else None, clock=VirtualClock() if servo else None)
    try:
        drv.enable()
        drv.home()
        tel = drv.telemetry()
        tol = 0 if cfg.kind == "stepper" else 1.0 / 360  # a stepper's zero is a microstep count
        assert abs(tel.phase) <= tol
        if cfg.kind == "stepper":
            drv.sim.home_position = drv.sim.stats()["position"]  # the pins' count at crank zero
        # half a turn at 20 rpm with the device's ramps
        plan = sc.constant(20.0, 0.5, cfg.max_accel, 1.0 / cfg.telemetry_hz / 2, traj)
        samples = drv.run_schedule(plan)
        t = np.array([s[0] for s in samples])
        assert len(samples) >= 0.5 * plan.duration * cfg.telemetry_hz
        assert np.all(np.diff(t) > 0)
        tel = drv.telemetry()
        assert np.isfinite([tel.phase, tel.velocity_rps, tel.time_s]).all()
        # a stepper ends on the planned microstep; a servo in velocity mode where its phase
        # loop brought it
        assert abs(tel.phase - 0.5) <= (0 if cfg.kind == "stepper" else 0.02)
        # the servo may still settle by an encoder tick after the stop
        assert tel.phase == pytest.approx(_position_rev(drv), abs=0 if cfg.kind == "stepper" else 2 / 4096)
        if cfg.kind == "dynamixel":
            assert tel.torque_Nm is not None and np.isfinite(tel.torque_Nm)
        assert _powered(drv)
        drv.emergency_stop()
        assert not _powered(drv)
    finally:
        drv.close()
    drv.close()  # a second close is a no-op
    with pytest.raises(DeviceError, match=cfg.name):
        drv.telemetry()


def test_a_simulated_clock_is_refused_where_time_is_real():
    """A VirtualClock drives simulated time only: a Dynamixel on a real port refuses it (the
    device file's port named), and a stepper refuses any clock (simavr runs in real time);
    both before anything is opened."""
    pytest.importorskip("dynamixel_sdk")
    from mechhw.drivers.dynamixel import DynamixelDriver
    from mechhw.errors import InputError

    cfg = load_device_config(ROOT / "configs" / "devices" / "xm430-usb.toml")
    with pytest.raises(InputError, match=r"xm430-usb\.toml: port: .*sim"):
        DynamixelDriver(cfg, clock=VirtualClock())
    stepper = load_device_config(ROOT / "configs" / "devices" / "sim-stepper.toml")
    with pytest.raises(ValueError, match="simavr"):
        open_device(stepper, clock=VirtualClock())
