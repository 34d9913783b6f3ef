"""Gear design speed: one non-circular pair, and the gear-train SQP for a 10+ gear train.

Each figure is compared with a baseline measured in the same run (these machines are noisy,
ratios travel better than milliseconds):

* non-circular pair (profile -> pitch curves, analysis, tooth fit, toothed outlines of both
  gears), against the same pipeline with the root fillets found by sampling the rack's
  roll densely (1601 roll angles, a loop over radii) instead of solving each cutter point's
  path for the radius in closed form;
* gear train (an input driver and four driving gears connected step by step, Problem 9 and
  the integer re-solve), SLSQP with analytic Jacobians against SLSQP with finite differences.

Writes the ``## Gears`` section of benchmarks/RESULTS.md and prints it. With ``--teeth``
it writes the ``## Printed non-circular teeth`` section instead: the rack-cut, checked outlines
of ``fab.gears.noncircular_teeth`` against the teeth laid along the pitch curves
(``NoncircularPair.outlines``, what ``mechhw gears noncircular`` draws), in time and in the
gaps shapely measures between the placed gears at 1440 phases.

    python benchmarks/bench_gears.py [--teeth]
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction
from pathlib import Path
from unittest import mock

import numpy as np

from mechhw.design.gears.involute import SpurGear
from mechhw.design.gears.noncircular import NoncircularPair, PhaseProfile
from mechhw.design.gears.train import GearTrain

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import best_of, machine, write_section  # noqa: E402

HEADING = "## Gears"
PROFILE = ([0.25, 0.5, 0.75], [0.15, 0.5, 0.85])


def noncircular_pair():
    pair = NoncircularPair(PhaseProfile(*PROFILE), 60.0)
    n, m = pair.fit_teeth(module=1.5)
    geo = pair.geometry()
    o1, o2 = pair.outlines(n, m)
    u = np.arange(720) / 720
    pair.radii(u)
    return n, geo, o1, o2


def dense_fillet_half_angle(self, radii):
    """Baseline: the cutter's points swept over 1601 roll angles; each radius by a scan of every path."""
    rf, w_ref, y_ref, xc, yc = self._rack()
    a, r, m = self.pressure_angle, self.pitch_radius, self.module
    t = np.linspace(-math.pi / 2, -a, 48)
    yf = np.linspace(yc - rf * math.sin(a), y_ref + m, 64)
    px = np.concatenate([np.linspace(0.0, xc, 8), xc + rf * np.cos(t), w_ref - (y_ref - yf) * math.tan(a)])
    py = np.concatenate([np.full(8, yc - rf), yc + rf * np.sin(t), yf])
    phi = np.linspace(-math.pi / 2, math.pi / 2, 1601)[:, None]
    qx, qy = px - r * phi, py + 0 * phi
    c, s = np.cos(-phi), np.sin(-phi)
    gx, gy = c * qx - s * qy, s * qx + c * qy
    rad = np.hypot(gx, gy)
    ang = np.arctan2(gy, gx) - (math.pi / 2 - math.pi / self.teeth)
    r0, r1, a0, a1 = rad[:-1], rad[1:], ang[:-1], ang[1:]
    lo, hi = np.minimum(r0, r1), np.maximum(r0, r1)
    out = np.full(radii.shape, np.inf)
    for k, R in enumerate(radii):
        hit = (lo <= R) & (hi >= R) & (hi > lo)
        if hit.any():
            w = (R - r0[hit]) / (r1[hit] - r0[hit])
            out[k] = np.min(a0[hit] + w * (a1[hit] - a0[hit]))
    return out


def train(jacobian: str):
    t = GearTrain(module=1.0, jacobian=jacobian)
    t.add_gear("input", [0, 0, 0], 1, target_radius=12)
    rng = np.random.default_rng(3)
    for k in range(4):
        ang = 2 * np.pi * k / 4 + 0.3
        w = Fraction(int(rng.choice([-2, -1, 1, 2])), int(rng.choice([1, 2])))
        t.add_gear(f"m{k}", [70 * math.cos(ang), 70 * math.sin(ang), 0], w, target_radius=12)
        t.connect("input", f"m{k}")
    return t


def main() -> None:
    n, geo, o1, o2 = noncircular_pair()
    t_pair = best_of(noncircular_pair, repeat=5)
    with mock.patch.object(SpurGear, "_fillet_half_angle", dense_fillet_half_angle):
        n_b, _, b1, b2 = noncircular_pair()
        t_pair_base = best_of(noncircular_pair, repeat=3)
    dev = max(np.abs(b1 - o1).max(), np.abs(b2 - o2).max())

    tr = train("analytic")
    n_gears, iters = len(tr.result()), tr.sqp_iterations
    t_train = best_of(lambda: train("analytic"), repeat=3)
    tr_fd = train("fd")
    t_train_fd = best_of(lambda: train("fd"), repeat=3)
    same = [g["teeth"] for g in tr.result()] == [g["teeth"] for g in tr_fd.result()]

    text = f"""{HEADING}

{machine()}. `python benchmarks/bench_gears.py`; best of several runs.

| what | time | baseline (same run) | ratio | budget |
|---|---|---|---|---|
| non-circular pair: profile -> pitch curves, analysis, {n} teeth on both gears | {1e3 * t_pair:.1f} ms | {1e3 * t_pair_base:.1f} ms (root fillet by dense roll sampling) | {t_pair_base / t_pair:.1f}x | 50 ms |
| gear train: input + 4 driving gears -> {n_gears} gears, 4 steps of Problem (9) + integer re-solve ({iters} SLSQP iterations) | {1e3 * t_train:.0f} ms | {1e3 * t_train_fd:.0f} ms (SLSQP, finite-difference Jacobians) | {t_train_fd / t_train:.1f}x | 1 s |

The baseline pair's outlines differ from the closed-form ones by at most {dev:.2g} mm (the sampling
error of the dense roll); the finite-difference train ends with {'the same' if same else 'different'} tooth counts.
"""
    write_section(HEADING, text)
    print(text)


TEETH_HEADING = "## Printed non-circular teeth"


def _elliptic(a=30.0, e=0.5, n=64):
    k = (1 - e) / (1 + e)
    u = np.arange(1, n) / n
    f = (2 * np.arctan(k * np.tan(np.pi * u)) + 2 * np.pi * np.round(u)) / (2 * np.pi)
    return NoncircularPair(PhaseProfile(u, f), 2 * a)


def _gaps(pair, o1, o2, phases=1440):
    """(phases overlapping, min gap, max gap) mm of the placed gears at ``phases`` phases (shapely)."""
    import shapely

    def rot(xy, t):
        c, s = math.cos(t), math.sin(t)
        return xy @ np.array([[c, s], [-s, c]])

    bad, gaps = 0, []
    for u in (np.arange(phases) + 0.37) / phases:
        q1 = shapely.Polygon(rot(o1, 2 * np.pi * u))
        q2 = shapely.Polygon(rot(o2, -2 * np.pi * float(pair.profile(u))) + [pair.distance, 0.0])
        if q1.intersects(q2) and q1.intersection(q2).area > 0:
            bad += 1
        else:
            gaps.append(q1.distance(q2))
    return bad, min(gaps), max(gaps)


def main_teeth() -> None:
    from mechhw.design.printing import DEFAULT_PROFILE
    from mechhw.fab.gears import noncircular_teeth

    rows = []
    for label, pair in (("timing profile, A = 60 mm", NoncircularPair(PhaseProfile(*PROFILE), 60.0)),
                        ("focal ellipses e = 0.5, A = 60 mm", _elliptic())):
        n, m = pair.fit_teeth(module=1.5)
        t_cut = best_of(lambda: noncircular_teeth(pair, n, m, DEFAULT_PROFILE), repeat=2)
        t_lay = best_of(lambda: pair.outlines(n, m), repeat=3)
        cut = noncircular_teeth(pair, n, m, DEFAULT_PROFILE)
        lay = pair.outlines(n, m)
        g_cut, g_lay = _gaps(pair, cut.outline1, cut.outline2), _gaps(pair, *lay)
        rows.append(f"| {label}, {n} teeth | {t_cut:.2f} s | {1e3 * t_lay:.0f} ms | {t_cut / t_lay:.0f}x | "
                    f"{g_cut[0]} / {g_cut[1]:.3f} / {g_cut[2]:.3f} | {g_lay[0]} / {g_lay[1]:.3f} / {g_lay[2]:.3f} | "
                    f"{cut.trimmed_phases} |")
    text = f"""{TEETH_HEADING}

{machine()}. `python benchmarks/bench_gears.py --teeth`; best of 2 (rack cut) and 3 (laid teeth).
Backlash 0.15 mm per gear (normal gap per flank side 0.141 mm when centred). Gaps: phases
overlapping / smallest gap / largest per-phase gap, mm, shapely over 1440 phases.

| pair | rack cut + 720-phase check | laid teeth (baseline) | ratio | rack cut: overlaps / min / max | laid: overlaps / min / max | phases trimmed |
|---|---|---|---|---|---|---|
{chr(10).join(rows)}
"""
    write_section(TEETH_HEADING, text)
    print(text)


if __name__ == "__main__":
    main_teeth() if "--teeth" in sys.argv[1:] else main()
