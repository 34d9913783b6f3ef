"""The motor's reflected inertia acts on the rotor joint of a world with backlash (MuJoCo keeps a
simple body's mass matrix in dof_M0, so World.attach must set it there too)."""

import math
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from mechhw.jobs.export import world_for_design  # noqa: E402

CRANK = Path(__file__).resolve().parents[2] / "tests" / "data" / "weighted_crank.toml"


def test_rotor_accelerates_with_the_motor_inertia():
    w = world_for_design(CRANK, {"backlash_deg": 1.0})
    J = 0.0125  # kg m^2, an XM430's rotor reflected through its gearbox
    w.attach(J, 0.0, 0.0)
    dt, tau = 1e-4, 0.6
    w.step(dt, tau)  # the rotor is mid-gap: only its own inertia (1e-5 kg m^2 body + J) resists
    alpha = w.w / dt
    assert alpha == pytest.approx(tau / (J + 1e-5), rel=1e-3)
    # free rotor inertia alone would give tau / 1e-5 = 60000 rad/s^2
    assert alpha < 100.0
    assert math.isfinite(w.crank_q)
