"""Calibration and bench numbers against closed forms and synthetic truth (no device)."""

import numpy as np
import pytest

from mechhw.calib.analysis import agreement, find_bindings, torque_margin
from mechhw.calib.servo import coarse, fit_servo

TWO_PI = 2 * np.pi


def _asym(c, wc):
    """An asymmetric crank load (no mirror symmetry): N m at crank phase c rev."""
    c = np.asarray(c, float)
    return 0.3 * np.sin(TWO_PI * c) + 0.15 * np.sin(2 * TWO_PI * c + 1.0) + 0.0 * np.asarray(wc)


def _runs(d, r, z_rev, kt, coul, visc, b_rev=0.0, speeds=(0.2, 0.4, 0.6), noise=0.0, seed=0):
    """Samples of constant-speed runs forward and back from the model in calib.servo's docstring."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("m", "w", "alpha", "I", "run")}
    k = 0
    for v in speeds:  # crank rev/s
        for sgn in (1, -1):
            c_enc = np.linspace(0, 1.2, 600) if sgn > 0 else np.linspace(1.2, 0, 600)
            P_enc = _asym(c_enc - 0.0, v)
            c_true = c_enc - 0.5 * b_rev * np.sign(P_enc)
            P = _asym(c_true, v)
            m = d * r * (c_enc + z_rev)  # encoder motor revs: c = d m / r - z
            w = np.full(len(m), sgn * d * r * v * TWO_PI)
            I = (d * P / r + coul * np.sign(w) + visc * w) / kt + rng.normal(0, noise, len(m))
            for key, val in (("m", m), ("w", w), ("alpha", np.zeros(len(m))), ("I", I), ("run", np.full(len(m), k))):
                cols[key].append(val)
            k += 1
    return {key: np.concatenate(v) for key, v in cols.items()}


@pytest.mark.parametrize("d", [1, -1])
def test_coarse_finds_direction_and_shift(d):
    data = _runs(d, 1.0, 0.1, 1.5, 0.05, 0.01)
    dd, r, z, cc = coarse(data["m"], data["I"], data["run"], _asym, 1.0, 0.4, direction0=1)
    assert dd == d and abs(r - 1.0) < 0.011 and abs(z - 0.1) < 1.5 / 360 and cc > 0.99


def test_fit_recovers_the_model_parameters():
    data = _runs(1, 2.0, 0.05, 1.6, 0.07, 0.015, b_rev=1.5 / 360, noise=0.002)
    f = fit_servo(data["m"], data["w"], data["alpha"], data["I"], data["run"], _asym, ratio0=2.0)
    assert f.direction == 1 and abs(f.ratio - 2.0) < 1e-3
    assert abs(f.zero_offset_deg - 18.0) < 0.1
    assert abs(f.backlash_deg - 1.5) < 0.1
    assert abs(f.torque_constant_Nm_per_A / 1.6 - 1) < 0.01
    assert abs(f.coulomb_friction_Nm / 0.07 - 1) < 0.02 and abs(f.viscous_friction_Nm_s / 0.015 - 1) < 0.05


def test_binding_window_and_phase():
    c = (np.arange(72) + 0.5) / 72
    excess = np.where(np.abs((c - 0.98 + 0.5) % 1 - 0.5) < 0.03, 0.2, 0.0)  # window across phase 0
    (b,) = find_bindings(c, excess, 0.1)
    assert abs((b.phase - 0.98 + 0.5) % 1 - 0.5) < 1 / 72 and abs(b.width - 5 / 72) < 1e-12  # centres 0.951 ... 1.007 and b.excess_Nm == 0.2
    assert find_bindings(c, excess, 0.3) == ()


def test_agreement_flags_a_repeated_bump_not_a_one_off():
    ph = np.linspace(0, 3, 3000, endpoint=False)
    pred = 0.4 * np.cos(TWO_PI * ph)
    meas = pred + 0.06  # an uncalibrated constant offset is not binding
    meas = meas + np.where(np.abs(ph % 1 - 0.3) < 0.025, 0.2, 0.0)  # every turn
    meas = meas + np.where(np.abs(ph - 1.7) < 0.01, 0.3, 0.0)  # one turn only
    a = agreement(ph, meas, pred, cycle=np.floor(ph).astype(int))
    assert len(a.bindings) == 1 and abs(a.bindings[0].phase - 0.3) < 5 / 360
    assert abs(a.offset_Nm - 0.06) < 1e-12


def test_margin_to_the_torque_speed_line():
    m, frac = torque_margin([0.5, -1.0, 0.2], [0.0, 0.5, -1.0], stall_Nm=2.0, no_load_rps=2.0)
    # line at 0, 0.5, 1 rev/s: 2, 1.5, 1 N m; margins 1.5, 0.5, 0.8
    assert m == pytest.approx(0.5) and frac == pytest.approx(0.25)
