"""mechhw against pylinkage (the strongest Python peer) on Theo Jansen's leg.

Measured in one run:
  1. one 360-step cycle of the holy-number leg: pylinkage's numba ``step_fast`` (and its raw
     numba kernel), its pure-Python ``step``, and mechhw's ``simulate`` (compile included)
     and ``solve`` on a precompiled model. The foot paths are verified to agree first.
  2. 1000 variants x 100 steps (seeded +-3 % perturbations of the holy numbers, kept only
     when valid for both): pylinkage's ``Ensemble.simulate`` batch API and a per-variant
     ``step_fast`` loop against mechhw's ``compile_batch`` + batched ``solve``.

pylinkage is a benchmark-only peer, never a mechhw dependency: without it this script
says so and writes "not installed" in its section. numba compiles both sides' kernels
(mechhw's closed-form plan and pylinkage's ``step_fast``); without it both run as plain
Python and the script says so. The headline ratios are also measured interleaved
(alternating rounds), which keeps them meaningful on a busy machine. Also measured:
``simulate_type("jansen", P, 100)``, the batch path from a parameter matrix.

Writes the ``## Against pylinkage (Jansen leg)`` section of benchmarks/RESULTS.md (other
sections are left as they are) and prints it.

    python benchmarks/bench_pylinkage.py [--quick] [--no-write] [--profile]
"""

from __future__ import annotations

import argparse
import atexit
import datetime
import math
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

# numba caches compiled pylinkage kernels next to pylinkage's sources (cache=True); a fresh
# cache directory makes the first call a real compilation (reported separately) and keeps
# this run from writing into site-packages. An explicit NUMBA_CACHE_DIR is respected.
if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_pylinkage_numba_")
    atexit.register(shutil.rmtree, os.environ["NUMBA_CACHE_DIR"], ignore_errors=True)

import numpy as np  # noqa: E402

from mechhw.design import mechanisms  # noqa: E402
from mechhw.design.model import compile_assembly, compile_batch  # noqa: E402
from mechhw.design.solver import simulate, solve  # noqa: E402
from mechhw.design.types import builtin, simulate_type  # noqa: E402
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import write_section as write_results_section  # noqa: E402

try:  # noqa: SIM105
    import pylinkage as pl
    from pylinkage._numba_compat import HAS_NUMBA
    from pylinkage.population import Ensemble
    from pylinkage.solver.simulation import simulate as pl_kernel
except ImportError:  # pragma: no cover - depends on the machine
    pl = None
    HAS_NUMBA = False

RESULTS = Path(__file__).with_name("RESULTS.md")
HEADING = "## Against pylinkage (Jansen leg)"
SEED = 20261213
N_VARIANTS = 1000
STEPS_CYCLE = 360
STEPS_BATCH = 100
PERTURB = 0.03
JOINTS = ("O", "Z", "M", "J1", "J2", "J3", "J4", "F")  # pylinkage component order
FOOT = JOINTS.index("F")


# ----- timing --------------------------------------------------------------------------------
def best_of(fn, repeat=7, number=1, warmup=1):
    """Best wall time (s) of one fn() call: min over `repeat` runs of `number` calls each."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def interleaved(fa, fb, rounds=40, number=3):
    """Best wall times (s) of fa() and fb(), measured in alternating rounds so that a change
    of machine load hits both sides alike: the ratio of a busy shared machine."""
    fa(), fb()
    best = [float("inf"), float("inf")]
    for _ in range(rounds):
        for i, fn in enumerate((fa, fb)):
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[i] = min(best[i], (time.perf_counter() - t0) / number)
    return best


def ms(s: float) -> str:
    v = s * 1e3
    return f"{v:.3f} ms" if v < 1 else f"{v:.2f} ms" if v < 100 else f"{v:.0f} ms"


# ----- the leg in both programs --------------------------------------------------------------
def drawn_points(P: np.ndarray, t0: float) -> dict[str, np.ndarray]:
    """Joint positions (B, 2) of mechhw's closed-form geometry at phase t0 (its branch)."""
    pts, _ = mechanisms._jansen_geom(np.atleast_2d(P), np.array([t0]))
    return {k: v[:, 0] for k, v in pts.items()}


def pyl_linkage(p: np.ndarray, steps: int):
    """pylinkage Linkage of the leg in mechhw's frame: crank axis O at the origin, fixed pivot
    Z = (-a, -l), crank counter-clockwise. Its ``step`` advances the crank before it reports,
    so the crank starts one step before phase 0 and the k-th reported pose is phase k/steps.
    The branch of every circle intersection follows the hint (nearest solution), so the
    joints start at mechhw's drawn pose there, which selects the same branch."""
    a, b, c, d, e, f, g, h, i, j, k, l, m = map(float, p)
    w = 2 * math.pi / steps
    q = {n: v[0] for n, v in drawn_points(p, -1.0 / steps).items()}
    O = pl.Ground(0.0, 0.0, name="O")
    Z = pl.Ground(-a, -l, name="Z")
    crank = pl.Crank(O, m, angular_velocity=w, initial_angle=-w, name="M")
    J1 = pl.RRRDyad(crank.output, Z, j, b, *q["J1"], name="J1")
    J2 = pl.RRRDyad(crank.output, Z, k, c, *q["J2"], name="J2")
    J3 = pl.RRRDyad(Z, J1, d, e, *q["J3"], name="J3")
    J4 = pl.RRRDyad(J3, J2, f, g, *q["J4"], name="J4")
    F = pl.RRRDyad(J2, J4, i, h, *q["F"], name="F")
    return pl.Linkage([O, Z, crank, J1, J2, J3, J4, F], name="jansen")


def pyl_dimensions(P: np.ndarray) -> np.ndarray:
    """Per-variant constraint vectors in ``Linkage.get_constraints()`` order."""
    cols = [mechanisms.JANSEN_NAMES.index(n) for n in "mjbkcdefgih"]
    return np.ascontiguousarray(P[:, cols])


def pyl_initial(P: np.ndarray, template: np.ndarray) -> np.ndarray:
    """(B, 8, 2) start positions: the template's pose as branch hints, each variant's Z."""
    X = np.repeat(template[None], len(P), axis=0)
    X[:, JOINTS.index("Z")] = np.stack([-P[:, 0], -P[:, 11]], axis=1)
    return X


def _revision() -> str:
    """The mechhw commit measured, and whether its design code had uncommitted changes (read-only git)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "mechhw/design"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown revision"
    if not rev:
        return "unknown revision"
    return f"mechhw {rev}" + (" + uncommitted changes in mechhw/design" if dirty else "")


# ----- machine -------------------------------------------------------------------------------
def machine() -> dict:
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "")
    except OSError:
        pass
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        nproc = os.cpu_count()
    info = dict(machine=platform.machine(), cpu=cpu, nproc=nproc, python=platform.python_version(),
                numpy=np.__version__, load=os.getloadavg()[0], rev=_revision())
    if pl is not None:
        info["pylinkage"] = pl.__version__
        if HAS_NUMBA:
            import numba
            info["numba"] = numba.__version__
    return info


# ----- 1. one cycle --------------------------------------------------------------------------
def bench_cycle(args) -> dict:
    R = {}
    typ = mechanisms.get("jansen")
    p = typ.default
    phases = np.arange(STEPS_CYCLE) / STEPS_CYCLE
    asm = typ.build(p)
    t0 = time.perf_counter()
    model = compile_assembly(asm)
    foot = simulate(asm, steps=STEPS_CYCLE).marker("P")  # (360, 3), component leg point F
    R["mh_first"] = time.perf_counter() - t0  # numba compiles the plan kernel (fresh cache dir)
    R["mh_z"] = float(np.abs(foot[:, 2]).max())
    rep = 3 if args.quick else 25
    R["mh_simulate"] = best_of(lambda: simulate(asm, steps=STEPS_CYCLE), rep, 3)
    R["mh_solve"] = best_of(lambda: solve(model, phases), rep, 3)
    R["mh_solve_norank"] = best_of(lambda: solve(model, phases, check_rank=False), rep, 3)
    R["mh_compile"] = best_of(lambda: compile_assembly(asm), rep, 3)
    R["mh_build"] = best_of(lambda: typ.build(p), rep, 3)
    long = np.arange(10 * STEPS_CYCLE) / (10 * STEPS_CYCLE)
    R["mh_solve_3600"] = best_of(lambda: solve(model, long, check_rank=False), rep, 1)
    R["mh_trace"] = best_of(lambda: typ.trace(p, phases), rep, 10)
    if pl is None:
        return R

    L = pyl_linkage(p, STEPS_CYCLE)
    init = L.get_coords()
    R["pl_build"] = best_of(lambda: pyl_linkage(p, STEPS_CYCLE), rep, 10)

    def run_step():
        L.set_coords(init)
        return list(L.step(STEPS_CYCLE))

    path_step = np.array([s[FOOT] for s in run_step()], dtype=float)
    R["dev_step"] = float(np.abs(path_step - foot[:, :2]).max())

    L.set_coords(init)
    t0 = time.perf_counter()
    traj = L.step_fast(STEPS_CYCLE)  # first call: numba compiles (or the kernel runs as Python)
    R["pl_fast_first"] = time.perf_counter() - t0
    R["dev_fast"] = float(np.abs(traj[:, FOOT] - foot[:, :2]).max())

    def run_fast():
        L.set_coords(init)
        return L.step_fast(STEPS_CYCLE)

    R["pl_step"] = best_of(run_step, rep, 3)
    R["pl_fast"] = best_of(run_fast, rep, 50 if HAS_NUMBA else 1)
    # the numba kernel alone, without step_fast's Python bookkeeping (sync of positions)
    sd = L._solver_data
    x0 = sd.positions.copy()
    args_k = (sd.constraints, sd.joint_types, sd.parent_indices, sd.constraint_offsets, sd.solve_order)
    traj_k = pl_kernel(x0.copy(), *args_k, STEPS_CYCLE, 1.0)
    R["dev_kernel"] = float(np.abs(traj_k[:, FOOT] - foot[:, :2]).max())
    R["pl_kernel"] = best_of(lambda: pl_kernel(x0.copy(), *args_k, STEPS_CYCLE, 1.0), rep, 50 if HAS_NUMBA else 1)
    R["pl_compile"] = max(R["pl_fast_first"] - R["pl_fast"], 0.0)
    R["alt_mh"], R["alt_pl"] = interleaved(lambda: solve(model, phases), run_fast, 10 if args.quick else 60)
    R["pl_fastest"] = min(R["pl_fast"], R["pl_kernel"])
    return R


# ----- 2. 1000 variants ----------------------------------------------------------------------
def draw_variants(n: int):
    """Seeded +-3 % perturbations, kept while valid for both programs, until n are kept.

    Valid for mechhw: its type check (every loop closes, transmission angle >= 5 deg over
    the cycle). Valid for pylinkage: its batch simulation has no NaN over the cycle.
    """
    typ = mechanisms.get("jansen")
    rng = np.random.default_rng(SEED)
    kept, drawn, rej_mh, rej_pl = [], 0, 0, 0
    tmpl = None
    if pl is not None:
        tmpl = np.array(pyl_linkage(typ.default, STEPS_BATCH).get_coords(), dtype=float)
    while sum(len(k) for k in kept) < n:
        P = typ.default * (1.0 + rng.uniform(-PERTURB, PERTURB, size=(n, typ.nparams)))
        drawn += len(P)
        ok = typ.valid_batch(P)
        rej_mh += int((~ok).sum())
        if pl is not None:
            L = pyl_linkage(typ.default, STEPS_BATCH)
            tr = Ensemble(L, pyl_dimensions(P), pyl_initial(P, tmpl)).simulate(STEPS_BATCH, store=False)
            okp = ~np.isnan(tr).any(axis=(1, 2, 3))
            rej_pl += int((ok & ~okp).sum())
            ok &= okp
        kept.append(P[ok])
    P = np.concatenate(kept)[:n]
    return P, dict(drawn=drawn, rej_mh=rej_mh, rej_pl=rej_pl)


def bench_batch(args) -> dict:
    typ = mechanisms.get("jansen")
    n = args.variants
    t_draw = time.perf_counter()
    P, R = draw_variants(n)
    R["n"] = len(P)
    R["screen"] = time.perf_counter() - t_draw
    t = np.arange(STEPS_BATCH) / STEPS_BATCH
    rep_build = 1 if args.quick else 2
    rep_solve = 3 if args.quick else 9

    def build():
        return compile_batch(typ.build_batch(P))

    # the data path: parameter matrix -> compiled arrays -> plan, everything included
    builtin.cache_clear()
    t0 = time.perf_counter()
    builtin("jansen")
    R["mh_type_setup"] = time.perf_counter() - t0  # once per type: template, plan, branch
    R["mh_type"] = best_of(lambda: simulate_type("jansen", P, STEPS_BATCH), rep_solve, 1)
    rt = simulate_type("jansen", P, STEPS_BATCH)
    R["mh_type_ok"] = int(rt.ok.sum())
    R["mh_type_vs_closed_form"] = float(np.abs(typ.trace_batch(P, t) - rt.markers[:, :, 0]).max())
    R["mh_build"] = best_of(build, rep_build, 1, warmup=0)
    M = build()
    R["mh_solve"] = best_of(lambda: solve(M, t, check_rank=False), rep_solve, 1)
    res = solve(M, t, check_rank=False)
    R["mh_ok"] = int(res.ok.sum())
    R["mh_total"] = R["mh_build"] + R["mh_solve"]
    foot = res.markers[:, :, 0, :2]  # (n, 100, 2)
    R["mh_vs_closed_form"] = float(np.abs(typ.trace_batch(P, t)[..., :2] - foot).max())
    R["mh_trace_batch"] = best_of(lambda: typ.trace_batch(P, t), rep_solve, 1)
    R["P"] = P
    if pl is None:
        return R

    tmpl_linkage = pyl_linkage(typ.default, STEPS_BATCH)
    tmpl = np.array(tmpl_linkage.get_coords(), dtype=float)
    expect = pyl_dimensions(typ.default[None])[0]
    if not np.allclose(tmpl_linkage.get_constraints(), expect):
        raise RuntimeError("pylinkage's constraint order changed: fix pyl_dimensions()")

    # (i) the batch API: Ensemble of one topology, simulate() all members
    def ens_setup():
        e = Ensemble(pyl_linkage(typ.default, STEPS_BATCH), pyl_dimensions(P), pyl_initial(P, tmpl))
        e.template  # noqa: B018 - compiles the shared SolverData
        return e

    R["pl_ens_setup"] = best_of(ens_setup, rep_solve, 1)
    ens = ens_setup()
    R["pl_ens_solve"] = best_of(lambda: ens.simulate(STEPS_BATCH, store=False), rep_solve, 1)
    tr = ens.simulate(STEPS_BATCH, store=False)
    R["dev_ens"] = float(np.abs(tr[:, :, FOOT] - foot).max())
    few = [0, 1, 2, len(P) // 2, len(P) - 1]
    R["dev_few"] = [float(np.abs(tr[b, :, FOOT] - foot[b]).max()) for b in few]
    R["few"] = few

    # (ii) a plain loop: one Linkage, set constraints and start pose per variant, step_fast
    dims, X0 = pyl_dimensions(P), pyl_initial(P, tmpl)
    Lp = pyl_linkage(typ.default, STEPS_BATCH)

    def loop():
        out = np.empty((len(P), STEPS_BATCH, 2))
        for b in range(len(P)):
            Lp.set_constraints(dims[b])
            Lp.set_coords(X0[b])
            out[b] = Lp.step_fast(STEPS_BATCH)[:, FOOT]
        return out

    R["pl_loop"] = best_of(loop, rep_build, 1)
    R["dev_loop"] = float(np.abs(loop() - foot).max())
    R["pl_ens_total"] = R["pl_ens_setup"] + R["pl_ens_solve"]

    def ens_all():
        return ens_setup().simulate(STEPS_BATCH, store=False)

    R["alt_type"], R["alt_ens"] = interleaved(lambda: simulate_type("jansen", P, STEPS_BATCH), ens_all,
                                              3 if args.quick else 12, 1)
    return R


# ----- profile of mechhw's side ---------------------------------------------------------------
def _profiled(fn):
    import cProfile
    import pstats

    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    st = pstats.Stats(pr)
    st.calc_callees()
    return st


def _label(key) -> str:
    f, line, name = key
    if f == "~":  # a builtin: "<method 'copy' of 'numpy.ndarray' objects>", "<built-in method x>"
        mt = re.match(r"<method '(\w+)' of '(?:[\w]+\.)*(\w+)' objects>", name)
        if mt:
            return f"{mt.group(2)}.{mt.group(1)}"
        return name.replace("<built-in method ", "").rstrip(">")
    if name.startswith("<"):
        return f"{Path(f).stem}.py:{line} {name}"
    return f"{Path(f).stem}.{name}"


def _find(st, file_end: str, name: str):
    return next((k for k in st.stats if k[0].endswith(file_end) and k[2] == name), None)


def hot_spots(st, parents, top=6) -> tuple[list, list]:
    """(stages, self): the callees of the ``parents`` (file suffix, function) by inclusive time,
    and the functions with the most own time, each as (label, share of the profiled total)."""
    total = max(st.total_tt, 1e-12)
    stages: dict[str, float] = {}
    keys = [k for k in (_find(st, fe, nm) for fe, nm in parents) if k is not None]
    for k in keys:
        for ck, (_, _, _, ct) in st.all_callees.get(k, {}).items():
            if ck in keys:
                continue
            lab = _label(ck)
            stages[lab] = stages.get(lab, 0.0) + ct
    stages_l = sorted(((lab, ct / total) for lab, ct in stages.items()), key=lambda x: -x[1])[:top]
    own = sorted(((_label(k), v[2] / total) for k, v in st.stats.items()), key=lambda x: -x[1])[:top]
    return stages_l, own


def profile_mechhw(P, full=False):
    """cProfile of mechhw's three measured operations; returns {name: (stages, own)}.

    With ``full`` it also returns the printable pstats tables."""
    import io

    typ = mechanisms.get("jansen")
    t = np.arange(STEPS_BATCH) / STEPS_BATCH
    model = compile_assembly(typ.build(typ.default))
    ph = np.arange(STEPS_CYCLE) / STEPS_CYCLE
    M = compile_batch(typ.build_batch(P))
    solve(M, t, check_rank=False)
    solve(model, ph)
    jobs = {
        "cycle": (lambda: [solve(model, ph) for _ in range(50)],
                  [("solver.py", "solve"), ("solver.py", "run")], 50),
        "batch_solve": (lambda: [solve(M, t, check_rank=False) for _ in range(2)],
                        [("solver.py", "solve"), ("solver.py", "run")], 2),
        "batch_build": (lambda: compile_batch(typ.build_batch(P)),
                        [("mechanisms.py", "build"), ("model.py", "compile_batch")], len(P)),
    }
    out, text = {}, io.StringIO()
    for name, (fn, parents, per) in jobs.items():
        st = _profiled(fn)
        out[name] = hot_spots(st, parents) + (st.total_calls / per,)
        if full:
            st.stream = text
            text.write(f"\n### {name}\n")
            st.sort_stats("tottime").print_stats(15)
            st.sort_stats("cumulative").print_stats(15)
    return (out, text.getvalue()) if full else out


def _fmt_spots(spots) -> str:
    return ", ".join(f"`{lab}` {share:.0%}" for lab, share in spots if share >= 0.02)


# ----- report --------------------------------------------------------------------------------
def ratio(a, b) -> str:
    return f"{a / b:.2f}" if b else "-"


def section(info: dict, C: dict, B: dict, prof: dict) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [HEADING, ""]
    env = (f"`python benchmarks/bench_pylinkage.py` ({info['rev']}) on {info['machine']} "
           f"({info['cpu'] or 'cpu ?'}), nproc {info['nproc']}, Python {info['python']}, numpy {info['numpy']}")
    if pl is None:
        lines += [env + f", {now}.", "",
                  "pylinkage: not installed (`pip install pylinkage` to compare; it is never a mechhw "
                  "dependency). mechhw alone:", "",
                  f"- one 360-step cycle: `simulate(asm, steps=360)` {ms(C['mh_simulate'])}, "
                  f"`solve(m, phases)` {ms(C['mh_solve'])}.",
                  f"- {B['n']} variants x {STEPS_BATCH} steps: build+compile {ms(B['mh_build'])}, "
                  f"batched solve {ms(B['mh_solve'])}.", ""]
        return "\n".join(lines)
    nb = f"numba {info['numba']}" if HAS_NUMBA else "numba NOT installed (step_fast ran its kernel as plain Python)"
    lines += [env + f", pylinkage {info['pylinkage']}, {nb}; {now}, load average {info['load']:.2f} at start. "
              "Best of several runs after warm-up (time.perf_counter); numba compilation excluded from the "
              "timings and given on its own. Ratio = mechhw / pylinkage: below 1 mechhw is faster.", ""]
    per_phase = max(C["mh_solve_3600"] - C["mh_solve_norank"], 0.0) / (9 * STEPS_CYCLE)
    fixed = max(C["mh_solve_norank"] - per_phase * STEPS_CYCLE, 0.0)
    kind = "numba" if HAS_NUMBA else "uncompiled: numba missing"
    fastest = f"kernel alone ({kind})" if C["pl_kernel"] < C["pl_fast"] else f"step_fast ({kind})"
    lines += ["### One cycle, holy numbers, 360 steps", "",
              f"Same foot path first: pylinkage built in mechhw's frame (crank axis at the origin, Z = (-a, -l), "
              f"crank counter-clockwise from +x, one step of lead because its `step` turns the crank before it "
              f"reports; branch hints from mechhw's drawn pose). Max |foot(pylinkage) - marker P (leg.F)|: "
              f"`step` {C['dev_step']:.1e} mm, `step_fast` {C['dev_fast']:.1e} mm, kernel {C['dev_kernel']:.1e} mm "
              f"(mechhw's z stays {C['mh_z']:.0e}). No transformation was needed.", "",
              "| what | time per cycle | mechhw/pylinkage |", "|---|---|---|",
              f"| pylinkage `step_fast` ({kind}, public API) | {ms(C['pl_fast'])} | |",
              f"| pylinkage kernel `solver.simulation.simulate` alone ({kind}) | {ms(C['pl_kernel'])} | |",
              f"| pylinkage `step` (pure Python generator, collected with list()) | {ms(C['pl_step'])} | |",
              f"| mechhw `simulate(asm, steps=360)` incl. compile_assembly | {ms(C['mh_simulate'])} | "
              f"{ratio(C['mh_simulate'], C['pl_fastest'])} vs fastest ({fastest}); "
              f"{ratio(C['mh_simulate'], C['pl_fast'])} vs step_fast; {ratio(C['mh_simulate'], C['pl_step'])} vs step |",
              f"| mechhw `solve(m, phases)`, precompiled (default check_rank=True) | {ms(C['mh_solve'])} | "
              f"{ratio(C['mh_solve'], C['pl_fastest'])} vs fastest; {ratio(C['mh_solve'], C['pl_fast'])} vs step_fast; "
              f"{ratio(C['mh_solve'], C['pl_step'])} vs step |",
              f"| mechhw `solve(m, phases, check_rank=False)` | {ms(C['mh_solve_norank'])} | "
              f"{ratio(C['mh_solve_norank'], C['pl_fast'])} vs step_fast; {ratio(C['mh_solve_norank'], C['pl_step'])} vs step |",
              "",
              f"- **interleaved** (the two measured in alternating rounds, best of each, so that load changes "
              f"hit both alike): `solve(m, phases)` {ms(C['alt_mh'])} against `step_fast` {ms(C['alt_pl'])}: "
              f"**{ratio(C['alt_mh'], C['alt_pl'])}**.",
              (f"- numba compilation of pylinkage's kernel (first `step_fast`, fresh cache): "
               f"{C['pl_compile'] * 1e3:.0f} ms, excluded above; mechhw's first `simulate` (its plan kernel "
               f"compiled by numba into the same fresh cache) {C['mh_first'] * 1e3:.0f} ms, excluded above "
               "(later processes load the cache)." if HAS_NUMBA else
               "- numba is not installed: nothing was compiled, pylinkage's fast path ran as plain Python."),
              f"- set-up: pylinkage `Linkage` construction {ms(C['pl_build'])}; mechhw `t.build` (with its "
              f"720-phase validity check) {ms(C['mh_build'])}, `compile_assembly` {ms(C['mh_compile'])}.",
              f"- scaling: mechhw `solve` (check_rank=False) of 3600 phases takes {ms(C['mh_solve_3600'])} "
              f"against {ms(C['mh_solve_norank'])} for 360, i.e. about {ms(fixed)} fixed per call plus "
              f"{per_phase * 1e6:.1f} us a phase. The type's hand-written vectorized closed form "
              f"`t.trace(p, phases)` takes {ms(C['mh_trace'])} for the 360 phases "
              f"(not the general solver; shows what numpy costs for this geometry).", ""]
    n = B["n"]
    lines += [f"### {n} variants x {STEPS_BATCH} steps", "",
              f"Seed {SEED}, each of the 13 numbers times U(1-{PERTURB:g}, 1+{PERTURB:g}); drawn in rounds of "
              f"{n} until {n} were valid for both: {B['drawn']} drawn, {B['rej_mh']} refused by "
              f"mechhw's type check (a loop near a dead point: transmission angle < 5 deg), "
              f"{B['rej_pl']} more with NaN in pylinkage. mechhw solved {B['mh_ok']}/{n}. Screening "
              f"took {B['screen']:.2f} s and is counted on neither side.", "",
              f"Agreement of the foot paths over all {n} variants: Ensemble {B['dev_ens']:.1e} mm, step_fast loop "
              f"{B['dev_loop']:.1e} mm; variants {', '.join(map(str, B['few']))}: "
              f"{', '.join(f'{d:.1e}' for d in B['dev_few'])} mm. mechhw against its closed form: "
              f"{B['mh_vs_closed_form']:.1e} mm; `simulate_type` against the closed form "
              f"{B['mh_type_vs_closed_form']:.1e} mm ({B['mh_type_ok']}/{n} assembled). `simulate_type`'s once-per-type "
              f"set-up (template drawn, plan built, branch read; cached afterwards) took {ms(B['mh_type_setup'])}, "
              f"outside the timing.", "",
              f"Interleaved (alternating rounds, best of each): `simulate_type` {ms(B['alt_type'])} against "
              f"`Ensemble` set-up + `simulate` {ms(B['alt_ens'])}: **{ratio(B['alt_type'], B['alt_ens'])}**.", "",
              "The first row is the data path; the rows after it take the older route, one `Assembly` built and "
              "compiled per variant, kept as a baseline of the same run:", "",
              "| what | pylinkage | mechhw | mechhw/pylinkage |", "|---|---|---|---|",
              f"| **everything**: mechhw `simulate_type(\"jansen\", P, {STEPS_BATCH})` (parameter matrix -> compiled "
              f"arrays -> drawn pose -> cycle, every row checked; markers, states, ok); pylinkage `Ensemble` set-up + "
              f"`simulate` | {ms(B['pl_ens_total'])} | {ms(B['mh_type'])} | **{ratio(B['mh_type'], B['pl_ens_total'])}** |",
              f"| set-up: mechhw `compile_batch(t.build_batch(P))` (one vectorized check, then the builders); pylinkage constraint and start "
              f"arrays + `Ensemble` (template compiled) | {ms(B['pl_ens_setup'])} | {ms(B['mh_build'])} | "
              f"{ratio(B['mh_build'], B['pl_ens_setup'])} |",
              f"| solve only: mechhw `solve(model, t, check_rank=False)`; pylinkage `Ensemble.simulate` | "
              f"{ms(B['pl_ens_solve'])} | {ms(B['mh_solve'])} | {ratio(B['mh_solve'], B['pl_ens_solve'])} |",
              f"| total | {ms(B['pl_ens_total'])} | {ms(B['mh_total'])} | {ratio(B['mh_total'], B['pl_ens_total'])} |",
              f"| pylinkage plain loop (set_constraints, set_coords, step_fast per variant) | {ms(B['pl_loop'])} | "
              f"{ms(B['mh_total'])} total | {ratio(B['mh_total'], B['pl_loop'])} (total); "
              f"{ratio(B['mh_solve'], B['pl_loop'])} (solve only) |",
              f"| aside: the type's hand-written vectorized closed form `t.trace_batch(P, t)` (feet only, not "
              f"the general solver) | {ms(B['pl_ens_solve'])} | {ms(B['mh_trace_batch'])} | "
              f"{ratio(B['mh_trace_batch'], B['pl_ens_solve'])} |", ""]
    per_pl = B["pl_ens_solve"] / (n * STEPS_BATCH) * 1e9
    per_mh = B["mh_solve"] / (n * STEPS_BATCH) * 1e9
    overhead = (f"`step_fast` adds {ms(C['pl_fast'] - C['pl_kernel'])} of Python bookkeeping per call "
                "(copying the 8 joint positions between objects and arrays)."
                if C["pl_fast"] - C["pl_kernel"] > 0.05 * C["pl_kernel"] else
                "`step_fast`'s Python bookkeeping around the kernel (copying the 8 joint positions between "
                "objects and arrays) is within the timing noise.")
    lines += ["### What bounds each side", "",
              f"- pylinkage `step_fast` ({kind}): a scalar loop, 5 circle-circle intersections and a crank "
              f"rotation per step ({C['pl_kernel'] / STEPS_CYCLE * 1e9:.0f} ns a step in the kernel); " + overhead,
              f"- pylinkage `step`: Python attribute access and method dispatch per joint per step "
              f"({C['pl_step'] / STEPS_CYCLE * 1e6:.1f} us a step).",
              f"- pylinkage `Ensemble.simulate`: a Python loop over members, one kernel call ({kind}) each "
              f"({B['pl_ens_solve'] / n * 1e6:.0f} us a member, {per_pl:.0f} ns a pose); set-up is numpy "
              f"array building only.",
              f"- mechhw single cycle: about {ms(fixed)} of fixed cost per `solve` call "
              f"({prof['cycle'][2]:.0f} Python-level calls around one compiled run), then {per_phase * 1e6:.1f} us a phase; "
              f"check_rank adds {ms(max(C['mh_solve'] - C['mh_solve_norank'], 0))} (its SVD runs once per model). "
              f"cProfile of `solve`: stages {_fmt_spots(prof['cycle'][0])}; own time {_fmt_spots(prof['cycle'][1])}.",
              f"- mechhw batch solve: numpy over all {n} x {STEPS_BATCH} poses ({per_mh:.0f} ns a pose). "
              f"cProfile: stages {_fmt_spots(prof['batch_solve'][0])}; own time "
              f"{_fmt_spots(prof['batch_solve'][1])}.",
              f"- mechhw batch set-up: Python per variant ({B['mh_build'] / n * 1e3:.2f} ms and "
              f"{prof['batch_build'][2]:.0f} Python-level calls each). cProfile: "
              f"{_fmt_spots(prof['batch_build'][0])}; own time {_fmt_spots(prof['batch_build'][1])}.", ""]
    return "\n".join(lines)


def write_section(text: str) -> None:
    write_results_section(HEADING, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--variants", type=int, default=N_VARIANTS, help="variants in the batch test")
    ap.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md alone")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile summary of mechhw's side")
    args = ap.parse_args(argv)
    if pl is None:
        print("pylinkage is not installed: measuring mechhw only; its section will say 'not installed'. "
              "(`pip install pylinkage` for the comparison; it is not a mechhw dependency.)", file=sys.stderr)
    elif not HAS_NUMBA:
        print("numba is not installed: pylinkage's step_fast runs its kernel as plain Python.", file=sys.stderr)
    info = machine()
    C = bench_cycle(args)
    B = bench_batch(args)
    prof = profile_mechhw(B["P"], full=args.profile)
    if args.profile:
        prof, tables = prof
    text = section(info, C, B, prof)
    print(text)
    if pl is not None and max(C["dev_step"], C["dev_fast"], B["dev_ens"], B["dev_loop"]) > 1e-6:
        print("WARNING: foot paths differ by more than 1e-6 mm: the timings do not compare the same thing.",
              file=sys.stderr)
    if not args.no_write:
        write_section(text)
        print(f"(section written to {RESULTS})")
    if args.profile:
        print(tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
