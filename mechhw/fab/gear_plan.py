"""Which components of a built assembly are gears, which pairs mesh, and their printable outlines.

``plan_gears`` is the one call of ``mechhw build``: it finds the spur gears (``find_gears``:
constant-ratio phase connections between components on shafts whose pitch circles touch) and
the non-circular pairs (``find_noncircular``: a phase connection with a timing profile, whose
follower meshes with a gear that turns at constant speed against the profile's input), and
gives each one a tooth outline in its component's frame: involute spur teeth, or rack-cut
non-circular teeth (``mechhw.fab.gears.noncircular_teeth``), both with the print profile's
backlash and tip clearance. A gear that meshes with nothing it can be toothed against is a
disc of its tip radius, with a warning. Lengths mm, angles rad, phases rev.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mechhw.design.assembly import Assembly, Fixed, Phase
from mechhw.design.printing import PrintProfile
from mechhw.errors import FabricationError, ProfileError
from mechhw.fab.parts import GearShape

__all__ = ["Gear", "GearPlan", "NoncircularMesh", "find_gears", "find_noncircular", "groups", "plan_gears", "MODULES"]

MODULES = (2.0, 1.5, 1.25, 1.0)  # gear modules tried, in order, when a design file gives none
DISC_SEGMENTS = 256  # vertices of a toothless gear's disc


@dataclasses.dataclass
class Gear:
    """A gear found in an assembly: its pitch radius (the largest, for a non-circular one), module and teeth, mm."""

    name: str
    radius: float
    module: float
    teeth: int
    phase: float = 0.0  # rad, local angle of one tooth (set so meshing pairs engage at phase 0)
    kind: str = "spur"  # "spur" | "noncircular"


@dataclasses.dataclass
class NoncircularMesh:
    """A non-circular pair of a built assembly: the constant-speed ``driver`` (the pair's gear 1,
    mirrored) meshing with the ``follower`` whose phase connection carries the profile."""

    driver: str
    follower: str
    pair: object  # design.gears.noncircular.NoncircularPair
    teeth: object  # fab.gears.NoncircularTeeth (outlines in the pair's frames, the clearance check)
    outlines: tuple  # ((k, 2), (k, 2)) driver and follower outlines about their axes, in component frames


@dataclasses.dataclass
class GearPlan:
    """Every gear of a built assembly: found gears, meshing pairs, radii, printable shapes."""

    gears: dict  # name -> Gear (toothed ones)
    meshing: list  # (a, b): spur pairs, then non-circular pairs (driver, follower)
    pitch: dict  # name -> pitch radius (largest over the cycle), every gear, toothed or not
    shapes: dict  # name -> GearShape (outline about point "O" in the component's frame)
    tips: dict  # name -> (axis (2,) in the component's frame, largest radius of its outline)
    noncircular: list  # NoncircularMesh


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def groups(names: list[str], pairs: list) -> list[set]:
    """Connected groups of ``names`` under ``pairs`` (each name in exactly one group)."""
    parent = {n: n for n in names}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in pairs:
        parent[find(a)] = find(b)
    out: dict[str, set] = {}
    for n in names:
        out.setdefault(find(n), set()).add(n)
    return list(out.values())


def _on_shaft(asm: Assembly) -> set:
    return {c.component for c in asm.all_connections() if isinstance(c, Fixed) and c.free_phase}


def _centre(asm, model, states0, name) -> np.ndarray:
    """World xy (2,) of component ``name``'s point O at the state ``states0`` (N, 6)."""
    i = list(model.comp_names).index(name)
    return states0[i, :2] + _rot(states0[i, 5]) @ asm.component(name).points["O"][:2]


def find_gears(asm: Assembly, model, states0: np.ndarray, modules: dict | None = None,
               warnings: list | None = None, skip=()) -> tuple[dict, list, dict]:
    """The spur gears of ``asm`` and the pairs that mesh.

    A gear is a component on a shaft with points ``O`` (its axis) and ``pitch`` (on its pitch
    circle); two gears mesh when a constant-ratio ``phase`` connection with a negative ratio
    joins them and their axes are r1 + r2 apart at phase 0 (states0 (N, 6)). ``modules``
    {gear: mm} fixes a module (a character's design gives it); otherwise each meshing group
    takes the first of ``MODULES`` that gives every gear in it an integer tooth count >= 8.
    Tooth phases are set along the meshing graph so that each pair engages at phase 0.
    ``skip``: gears placed otherwise (non-circular pairs). Returns ({name: Gear}, [(a, b)],
    {name: pitch radius} of every gear not skipped, toothed or not).
    """
    warnings = warnings if warnings is not None else []
    skip = set(skip)
    on_shaft = _on_shaft(asm)
    radius = {c.name: float(np.linalg.norm(c.points["pitch"][:2] - c.points["O"][:2]))
              for c in asm.components if c.name in on_shaft and "O" in c.points and "pitch" in c.points
              and c.name not in skip}
    radius = {k: v for k, v in radius.items() if v > 0}
    ci = {n: i for i, n in enumerate(model.comp_names)}

    def centre(n):
        return _centre(asm, model, states0, n)

    mesh = []
    for c in asm.connections:
        if not isinstance(c, Phase) or c.a not in radius or c.b not in radius or c.profile is not None:
            continue
        if c.ratio >= 0:
            continue  # 1: keyed on one shaft; other positive ratios are not external pairs
        d = float(np.linalg.norm(centre(c.a) - centre(c.b)))
        if abs(d - radius[c.a] - radius[c.b]) > 1e-3 or abs(abs(c.ratio) - radius[c.b] / radius[c.a]) > 1e-6:
            warnings.append(f"gears {c.a}, {c.b}: axes {d:.3f} mm apart, ratio {c.ratio:g}, do not fit pitch radii "
                            f"{radius[c.a]:.3f} and {radius[c.b]:.3f} mm: not meshed")
            continue
        mesh.append((c.a, c.b))
    gears: dict[str, Gear] = {}
    for g in groups(list(radius), mesh):
        m = next((modules[n] for n in g if modules and n in modules), None)
        cands = [m] if m is not None else MODULES
        for mod in cands:
            z = {n: 2 * radius[n] / mod for n in g}
            if all(abs(v - round(v)) < 1e-6 and round(v) >= 8 for v in z.values()):
                break
        else:
            if len(g) == 1:  # meshes with no spur gear: a toothless disc
                warnings.append(f"gear {next(iter(g))}: no integer tooth count on modules {list(cands)} mm; "
                                "made as a disc of its pitch radius plus one module")
                continue
            raise FabricationError(f"gears {', '.join(sorted(g))}: pitch radii {[round(radius[n], 4) for n in sorted(g)]} "
                                   f"mm give no integer tooth count >= 8 on modules {list(cands)} mm")
        for n in g:
            gears[n] = Gear(n, radius[n], float(mod), int(round(z[n])))
    # tooth phases: breadth-first along the meshes, a tooth of the first gear on its first contact
    adj: dict[str, list[str]] = {}
    for a, b in mesh:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    done = set()
    for start in gears:
        if start in done:
            continue
        done.add(start)
        queue = [start]
        while queue:
            a = queue.pop(0)
            for b in adj.get(a, []):
                if b in done:
                    continue
                ga, gb = gears[a], gears[b]
                u = centre(b) - centre(a)
                th = np.arctan2(u[1], u[0])
                wa = states0[ci[a], 5] + ga.phase  # world angle of one of a's teeth
                pa = 2 * np.pi / ga.teeth
                delta = (wa - th) % pa  # a's nearest tooth lies delta past the contact line
                wb = th + np.pi + np.pi / gb.teeth - delta * ga.teeth / gb.teeth
                gb.phase = float(wb - states0[ci[b], 5])
                done.add(b)
                queue.append(b)
    return gears, mesh, radius


def _mirror(xy: np.ndarray) -> np.ndarray:
    """Mirror (n, 2) outlines in the x axis, keeping them counter-clockwise."""
    return (np.asarray(xy, float) * np.array([1.0, -1.0]))[::-1].copy()


def _fit(pair, names, modules, fallback, profile: PrintProfile):
    """(teeth, module) of a pair: the module a design gives its gears, else the first of ``fallback`` that fits."""
    given = [modules[n] for n in names if modules and n in modules]
    err = None
    for mod in (given[:1] or list(fallback)):
        try:
            return pair.fit_teeth(module=float(mod), min_module=profile.min_module)
        except ProfileError as e:
            err = e
    raise FabricationError(f"non-circular pair {names[0]}, {names[1]}: no tooth count fits on modules "
                           f"{given[:1] or list(fallback)} mm: {err.where}: {err.message}")


def find_noncircular(asm: Assembly, tr, profile: PrintProfile, modules: dict | None = None,
                     warnings: list | None = None, fallback=MODULES) -> list[NoncircularMesh]:
    """The non-circular pairs of ``asm`` over its trajectory ``tr`` (states (T, N, 6)), toothed.

    A follower is a component on a shaft with a point ``O`` whose phase connection carries a
    timing profile: alpha_follower = offset + 2 pi f(alpha_b / 2 pi), in the file's increasing
    form. Its mate (the pair's gear 1) is the component on another shaft whose angle changes by
    the opposite of b's (alpha_mate + alpha_b constant at every phase of ``tr``), at distance A
    from the follower's axis; with several, the one whose ``pitch`` radius and the follower's
    add up to A. The pair is the profile's at A, mirrored
    (the file form turns both gears the other way). Teeth: ``modules`` {gear: mm} when a design
    gives one, else the first of ``fallback`` whose tooth count fits. A profile with no such mate
    is warned about and left to be a disc.
    """
    from mechhw.design.gears.noncircular import NoncircularPair, PhaseProfile
    from mechhw.fab.gears import noncircular_teeth

    warnings = warnings if warnings is not None else []
    model = tr.model
    names = list(model.comp_names)
    shafts = [n for n in names if n in _on_shaft(asm) and "O" in asm.component(n).points]
    ang = np.unwrap(tr.states[:, :, 5], axis=0)  # (T, N)
    out, taken = [], set()
    for c in asm.connections:
        if not isinstance(c, Phase) or c.profile is None or c.a not in shafts or c.a in taken:
            continue
        prof = getattr(c.profile, "__self__", None)
        if not isinstance(prof, PhaseProfile):
            warnings.append(f"gear {c.a}: its profile is not a timing profile of samples; made as a disc")
            continue
        tb = ang[:, names.index(c.b)]
        ca = _centre(asm, model, tr.states[0], c.a)
        cands = []
        for g in shafts:
            tg = ang[:, names.index(g)]
            d = float(np.linalg.norm(_centre(asm, model, tr.states[0], g) - ca))
            if g in (c.a, c.b) or g in taken or d < 1e-6 or np.max(np.abs(tg - tg[0] + tb - tb[0])) > 1e-6:
                continue
            cands.append((g, d))
        if len(cands) > 1:
            def fits(gd):
                pts = [asm.component(n).points for n in (gd[0], c.a)]
                if not all("pitch" in p for p in pts):
                    return False
                return abs(sum(float(np.linalg.norm(p["pitch"][:2] - p["O"][:2])) for p in pts) - gd[1]) < 1e-3
            cands = [gd for gd in cands if fits(gd)] or cands
            if len(cands) > 1:
                warnings.append(f"gear {c.a}: {len(cands)} gears could be its non-circular mate; took {sorted(cands)[0][0]}")
            cands = sorted(cands)[:1]
        if not cands:
            warnings.append(f"gear {c.a}: no gear turns at constant speed against its profile's input {c.b}; "
                            "made as a disc")
            continue
        g, d = cands[0]
        pair = NoncircularPair(prof, d)
        n, m = _fit(pair, (g, c.a), modules, fallback, profile)
        teeth = noncircular_teeth(pair, n, m, profile)
        u0 = float(tb[0] / (2 * np.pi))  # the profile's input phase at phase 0
        cg = _centre(asm, model, tr.states[0], g)
        th = math.atan2(ca[1] - cg[1], ca[0] - cg[0])
        a1, a2 = tr.states[0, names.index(g), 5], tr.states[0, names.index(c.a), 5]
        o1 = _mirror(teeth.outline1) @ _rot(th - 2 * np.pi * u0 - a1).T
        o2 = _mirror(teeth.outline2) @ _rot(th + 2 * np.pi * float(prof(u0)) - a2).T
        out.append(NoncircularMesh(g, c.a, pair, teeth, (o1, o2)))
        taken |= {g, c.a}
    return out


def plan_gears(asm: Assembly, tr, profile: PrintProfile, modules: dict | None = None,
               warnings: list | None = None) -> GearPlan:
    """Every gear of ``asm`` (on shafts, simulated as ``tr``) with its printable outline (see the module doc)."""
    from mechhw.design.outlines import circle
    from mechhw.fab.gears import spur_outline

    warnings = warnings if warnings is not None else []
    nc = find_noncircular(asm, tr, profile, modules, warnings,
                          fallback=tuple(dict.fromkeys([*sorted(set((modules or {}).values())), *MODULES])))
    skip = {n for p in nc for n in (p.driver, p.follower)}
    gears, meshing, pitch = find_gears(asm, tr.model, tr.states[0], modules, warnings, skip=skip)
    shapes = {n: GearShape(spur_outline(g.module, g.teeth, profile, phase=g.phase), "O") for n, g in gears.items()}
    u = np.linspace(0.0, 1.0, 721)
    for p in nc:
        r = p.pair.radii(u)
        for k, n in enumerate((p.driver, p.follower)):
            gears[n] = Gear(n, float(r[k].max()), p.teeth.module, p.teeth.teeth, kind="noncircular")
            pitch[n] = float(r[k].max())
            shapes[n] = GearShape(p.outlines[k], "O")
        meshing.append((p.driver, p.follower))
    mod = {n: gears[n].module if n in gears else (modules or {}).get(n, MODULES[-1]) for n in pitch}
    tips = {}
    for n in pitch:
        axis = asm.component(n).points["O"][:2]
        if n in shapes:
            tips[n] = (axis, float(np.hypot(*np.asarray(shapes[n].outline, float).T).max()))
        else:
            tips[n] = (axis, pitch[n] + mod[n])
            shapes[n] = GearShape(circle((0.0, 0.0), tips[n][1], DISC_SEGMENTS), "O")
    return GearPlan(gears, meshing, pitch, shapes, tips, nc)
