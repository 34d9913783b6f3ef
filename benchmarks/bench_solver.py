"""Solver benchmarks (foundation issue): cycles, batches, IFT gradients, memory.

Run: ``python benchmarks/bench_solver.py``; writes the section "## Solver" of RESULTS.md.
Every figure is compared with a baseline measured in the same run (ratios, since these
machines are shared and noisy): earlier commits of this solver (``BASELINE_REVS``), the
generic Newton path of this same solver, per-member loops, finite differences of re-solves.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import best_of, machine, write_section  # noqa: E402

from mechhw.design import mechanisms  # noqa: E402
from mechhw.design.model import compile_assembly, compile_batch  # noqa: E402
from mechhw.design.sensitivity import finite_difference_markers, sensitivities  # noqa: E402
from mechhw.design.solver import simulate, solve  # noqa: E402
from mechhw.design.walker import walker  # noqa: E402
from mechhw.files import load_assembly  # noqa: E402

HEADING = "## Solver"
ROOT = Path(__file__).resolve().parents[1]


def row(what, ours, base, base_name, target=None):
    ratio = base / ours
    tgt = "" if target is None else (" (target <= %s: %s)" % (target[0], "met" if ours <= target[1] else "MISSED"))
    return f"| {what} | {ours * 1e3:.2f} ms{tgt} | {base_name} {base * 1e3:.1f} ms | {ratio:.1f}x |"


def peak_memory() -> dict:
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking parent across exec
    code = (
        "import numpy as np, tracemalloc\n"
        "def hwm():\n"
        "    return int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])\n"
        "from mechhw.design.walker import walker\n"
        "from mechhw.design.model import compile_assembly\n"
        "from mechhw.design.solver import solve\n"
        "m = compile_assembly(walker())\n"
        "r0 = hwm()\n"
        "tracemalloc.start(); solve(m, np.arange(100) / 100); cur, peak = tracemalloc.get_traced_memory()\n"
        "import json; print(json.dumps({'rss_before_kb': r0, 'rss_peak_kb': hwm(), 'traced_peak_b': peak}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


_AT_TREE = r"""
import json, sys, time
import numpy as np
from mechhw.design import mechanisms
from mechhw.design.model import compile_assembly
from mechhw.design.solver import solve
from mechhw.design.walker import walker
def best(fn, n):
    fn(); b = 1e9
    for _ in range(n):
        t = time.perf_counter(); fn(); b = min(b, time.perf_counter() - t)
    return b
jt = mechanisms.get("jansen")
mj = compile_assembly(jt.build(jt.default))
mw = compile_assembly(walker())
asm = mechanisms.get("fourbar").build(mechanisms.get("fourbar").default)
for c in asm.components:
    c.euler = np.array([0.2, 0.3, 0.0])  # the same four-bar in a tilted plane: the spatial path
ms = compile_assembly(asm)
assert not ms.planar
ph360, ph100, ph90 = np.arange(360) / 360, np.arange(100) / 100, np.arange(90) / 90
out = dict(jansen=best(lambda: solve(mj, ph360), 30), walker=best(lambda: solve(mw, ph100), 7),
           spatial=best(lambda: solve(ms, ph90), 5))
print(json.dumps(out))
"""


#: the last commit before the compiled plan (issue 12), and the last before the work on the
#: per-call overhead of ``solve``: the two "before"s of the speed work
BASELINE_REVS = ("e0674da", "ec14778")


def against_baselines(revs=BASELINE_REVS, rounds: int = 2) -> dict:
    """The same three solves in this tree and in each commit's tree (``git archive``, a
    read-only git command), each in a fresh process, the trees taking turns ``rounds``
    times: {"now" or rev: best times}. A commit's tree compiles its numba kernels afresh."""
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        trees = {"now": str(ROOT)}
        for rev in revs:
            trees[rev] = os.path.join(d, rev)
            os.makedirs(trees[rev])
            tar = subprocess.run(["git", "archive", rev, "mechhw"], cwd=ROOT, capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", trees[rev]], input=tar, check=True)
        runs: dict = {k: [] for k in trees}
        for _ in range(rounds):
            for key, tree in trees.items():
                env = dict(os.environ, PYTHONPATH=tree)
                res = subprocess.run([sys.executable, "-c", _AT_TREE], cwd=tree, env=env, capture_output=True,
                                     text=True, check=True)
                runs[key].append(json.loads(res.stdout.strip().splitlines()[-1]))
    return {k: {n: min(r[n] for r in v) for n in v[0]} for k, v in runs.items()}


def main() -> str:
    import os

    rows = []
    notes = []
    load0 = os.getloadavg()[0]
    best = against_baselines()
    now = best["now"]
    for key, what in (("jansen", "Jansen leg, 360-step cycle, precompiled `solve`"),
                      ("walker", "walker, 100 steps, precompiled `solve`"),
                      ("spatial", "tilted four-bar (spatial Newton path), 90 steps, `solve`")):
        for rev in BASELINE_REVS:
            rows.append(row(f"{what} (against commit {rev})", now[key], best[rev][key], f"commit {rev}"))
    # 1. four-bar, one 360-step cycle
    fb = load_assembly(ROOT / "mechhw" / "examples" / "fourbar.toml")
    m = compile_assembly(fb)
    ph360 = np.arange(360) / 360
    t_sim = best_of(lambda: simulate(fb, steps=360), 7)
    t_solve = best_of(lambda: solve(m, ph360), 7)
    t_newton = best_of(lambda: solve(m, ph360, closed_form=False), 3)
    rows.append(row("four-bar, 360-step cycle, `simulate` incl. compile + rank check", t_sim, t_newton,
                    "Newton path", ("20 ms", 0.020)))
    rows.append(row("four-bar, 360-step cycle, precompiled `solve`", t_solve, t_newton, "Newton path"))
    # 2. ~90-component walker, 100 steps
    w = walker()
    mw = compile_assembly(w)
    ph100 = np.arange(100) / 100
    ncomp, nconn = len(w.components), len(w.all_connections())
    t_w = best_of(lambda: solve(mw, ph100), 5)
    t_wn = best_of(lambda: solve(mw, ph100, closed_form=False), 1)
    t_wc = best_of(lambda: compile_assembly(w), 3)
    dev = np.abs(solve(mw, ph100).markers - solve(mw, ph100, closed_form=False).markers).max()
    rows.append(row(f"walker ({ncomp} components, {nconn} connections), 100 steps", t_w, t_wn, "Newton path",
                    ("300 ms", 0.300)))
    notes.append(f"walker: compile {t_wc * 1e3:.1f} ms (once); plan and Newton agree to {dev:.1e} mm "
                 f"(Newton tolerance 1e-9 x size)")
    # 3. batched: 1000 four-bars x 100 phases
    fbt = mechanisms.get("fourbar")
    rng = np.random.default_rng(0)
    P = fbt.sample(rng, 1000)
    asms = [fbt.build(p) for p in P]
    t_build = best_of(lambda: [fbt.build(p) for p in P], 2)
    t_comp = best_of(lambda: compile_batch(asms), 2)
    mb = compile_batch(asms)
    t_batch = best_of(lambda: solve(mb, ph100, check_rank=False), 5)
    singles = [compile_assembly(a) for a in asms[:100]]
    t_loop = best_of(lambda: [solve(s, ph100, check_rank=False) for s in singles], 2) * 10
    rows.append(row("1000 four-bars x 100 phases, batched solve", t_batch, t_loop, "loop of single solves (100, x10)",
                    ("1 s", 1.0)))
    rows.append(row("1000 four-bars x 100 phases, build + compile + solve", t_build + t_comp + t_batch, t_loop,
                    "loop of single solves"))
    t_nb = best_of(lambda: solve(compile_batch(asms[:100]), ph100, check_rank=False, closed_form=False), 1) * 10
    notes.append(f"batched Newton path (no plan), 1000 x 100 extrapolated from 100: {t_nb:.2f} s; "
                 f"building the 1000 assemblies {t_build * 1e3:.0f} ms, compiling them {t_comp * 1e3:.0f} ms")
    # 4. IFT versus finite differences, a 12-parameter mechanism (Jansen leg, 12 of 13 numbers)
    jt = mechanisms.get("jansen")
    p13 = jt.default.copy()

    def build12(q):
        return jt.build(np.r_[q, p13[12]])

    q0 = p13[:12]
    t_ift = best_of(lambda: sensitivities(build12, q0, ph100), 3)
    t_fd = best_of(lambda: finite_difference_markers(build12, q0, ph100), 3)

    def fd_newton():
        h = 1e-6 * np.maximum(1, np.abs(q0))
        for k in range(12):
            for sg in (1, -1):
                q = q0.copy()
                q[k] += sg * h[k]
                solve(compile_assembly(build12(q)), ph100, check_rank=False, closed_form=False)

    t_fdn = best_of(fd_newton, 1)
    err = np.abs(sensitivities(build12, q0, ph100).dmarkers_dp - finite_difference_markers(build12, q0, ph100, 1e-5)).max()
    rows.append(row("IFT dx/dp, 12 parameters x 100 phases", t_ift, t_fdn, "FD of Newton re-solves", ("20x faster", t_fdn / 20)))
    rows.append(row("IFT dx/dp, 12 parameters x 100 phases", t_ift, t_fd, "FD of closed-form re-solves"))
    notes.append(f"IFT agrees with FD of re-solves to {err:.1e} mm/unit. With the closed-form plan a re-solve "
                 f"costs about as much as rebuilding the assembly, so FD of plan re-solves is the honest floor; "
                 f"the paper's 20-30x is against Newton re-solves")
    # 5. peak memory of the 90-component cycle
    mem = peak_memory()
    notes.append(f"peak memory of the walker cycle (fresh process, 100 steps): process peak RSS "
                 f"{mem['rss_peak_kb'] / 1024:.0f} MB (of which imports etc. before the solve "
                 f"{mem['rss_before_kb'] / 1024:.0f} MB), solve's own allocations peak "
                 f"{mem['traced_peak_b'] / 2**20:.1f} MB (target <= 200 MB)")
    load = f"load average {load0:.2f} at start, {os.getloadavg()[0]:.2f} at the end (2 cores shared)"
    text = [f"`python benchmarks/bench_solver.py` on {machine()}, {load}. Best of several runs; "
            "ratio = baseline / ours.", "",
            "| what | ours | baseline (same run) | ratio |", "|---|---|---|---|", *rows, ""]
    text += [f"- {n}" for n in notes]
    return "\n".join(text) + "\n"


if __name__ == "__main__":
    section = main()
    write_section(HEADING, section)
    print(section)
