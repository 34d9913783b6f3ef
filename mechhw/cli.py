"""The ``mechhw`` command: argparse only; each command calls one ``mechhw.jobs`` function and prints.

Exit codes: 0 ok; 2 bad input (one line naming file and field); 3 the assembly cannot be
simulated (the diagnosis); 4 a device failed (motor stopped, log kept).
"""

from __future__ import annotations

import argparse
import sys

from mechhw.errors import InputError, MechhwError

# Each subcommand is one ``_add_<name>(sub)`` that registers its parser and sets
# ``func``; handlers import the library lazily so ``mechhw --help`` stays fast.


# ----- simulate / demo --------------------------------------------------------------------
def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate an assembly file over one input cycle")
    p.add_argument("file", help="assembly TOML (docs/assembly-format.md)")
    p.add_argument("--steps", type=int, default=360, help="phase steps per cycle (default 360)")
    p.add_argument("--rpm", type=float, default=10.0, help="input speed for the torque (default 10)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args) -> int:
    from mechhw.jobs.simulate import simulate_file

    result = simulate_file(args.file, steps=args.steps, rpm=args.rpm, out=args.out)
    print(result.summary())
    return 0


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="run the bundled example end to end and write its outputs")
    p.add_argument("--out", default="demo-out", help="output directory (default ./demo-out)")
    p.set_defaults(func=_run_demo)


def _run_demo(args) -> int:
    from mechhw.jobs import demo

    return demo.run(args.out)


# ----- sim ----------------------------------------------------------------------------------
def _add_sim(sub) -> None:
    p = sub.add_parser("sim", help="run a bundled device simulator on a pty")
    kinds = p.add_subparsers(dest="sim_kind", metavar="KIND", required=True)
    d = kinds.add_parser("dxl", help="simulated Dynamixel bus (Protocol 2.0); prints 'port: /dev/pts/N' first")
    d.add_argument("--model", default="XM430-W350", help="XM430-W350 (default) or XL430-W250")
    d.add_argument("--id", type=int, action="append", dest="ids", help="servo ID (repeat for several; default 1)")
    d.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    d.add_argument("--load", metavar="DESIGN", help="crank load: torque.csv (phase,torque_Nm) or a design TOML")
    d.add_argument("--ratio", type=float, default=1.0, help="servo revs per crank rev for the load (default 1)")
    d.add_argument("--tcp", type=int, metavar="PORT", help="also listen on 127.0.0.1:PORT (socket:// transport)")
    d.set_defaults(func=_run_sim_dxl)
    s = kinds.add_parser("stepper", help="our stepper firmware under simavr; prints 'port: /dev/pts/N' first")
    s.add_argument("--load", metavar="DESIGN", help="design TOML: the motor turns its MuJoCo model (needs --pull-out)")
    s.add_argument("--pull-out", type=float, default=0.0,
                   help="motor holding torque at standstill, N m: the rotor slips past it (needed with --load)")
    s.add_argument("--no-load-rpm", type=float, default=600.0, help="motor rpm where pull-out falls to 0 (600)")
    s.add_argument("--tcp", type=int, metavar="PORT", help="also listen on 127.0.0.1:PORT (socket:// transport)")
    s.set_defaults(func=_run_sim_stepper)


def _run_sim_dxl(args) -> int:
    from mechhw.jobs.sim import serve_dxl_tcp

    return serve_dxl_tcp(args.model, ids=args.ids or [1], baud=args.baud, load_path=args.load, ratio=args.ratio,
                         tcp=args.tcp)


def _run_sim_stepper(args) -> int:
    from mechhw.jobs.sim import serve_stepper

    return serve_stepper(args.load, args.pull_out, args.no_load_rpm, tcp=args.tcp)


# ----- metric -----------------------------------------------------------------------------
def _add_metric(sub) -> None:
    p = sub.add_parser("metric", help="train the curve metric from labelled pairs (paper Sec. 5.2)")
    msub = p.add_subparsers(dest="metric_command", metavar="ACTION", required=True)
    t = msub.add_parser("train", help="solve for the metric weights; writes a metric JSON")
    t.add_argument("pairs", help="labelled pairs JSON (docs/metric.md)")
    t.add_argument("--out", required=True, help="metric JSON to write")
    t.add_argument("--gamma", type=float, default=1.0, help="dissimilar pairs' min distance (default 1)")
    t.add_argument("--k-reg", type=float, default=1e-3, help="weight regularizer k_reg (default 1e-3)")
    t.add_argument("--samples", type=int, default=64, help="points per resampled curve (default 64)")
    t.set_defaults(func=_run_metric_train)
    g = msub.add_parser("make-pairs", help="write the synthetic training pairs (the shipped set is seed 0)")
    g.add_argument("--out", required=True, help="pairs JSON to write")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.set_defaults(func=_run_metric_make_pairs)


def _run_metric_train(args) -> int:
    from mechhw.jobs.metric import train_metric

    m = train_metric(args.pairs, args.out, gamma=args.gamma, k_reg=args.k_reg, samples=args.samples)
    w = ", ".join(f"{n}={x:.4g}" for n, x in zip(m.names, m.weights))
    i = m.info
    print(f"trained on {i['similar']} similar + {i['dissimilar']} dissimilar pairs in "
          f"{i['slsqp_seconds'] * 1e3:.1f} ms: {w}")
    print(f"similar below gamma: {i['similar_below_gamma']:.0%}; wrote {args.out}")
    return 0


def _run_metric_make_pairs(args) -> int:
    from mechhw.jobs.metric import make_pairs

    pairs, _ = make_pairs(args.out, seed=args.seed)
    print(f"wrote {len(pairs)} labelled pairs ({int(pairs.similar.sum())} similar) to {args.out}")
    return 0


# ----- db / synthesize ----------------------------------------------------------------------
def _add_db(sub) -> None:
    p = sub.add_parser("db", help="the motion database of mechanism curves (paper Sec. 4.1)")
    dsub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    b = dsub.add_parser("build", help="explore the mechanism types by Poisson-disk sampling; writes an NPZ")
    b.add_argument("--types", nargs="+", metavar="TYPE",
                   help="mechanism types: built-in names and/or mechanism-type files (*.toml, "
                        "docs/mechanism-types.md), space- or comma-separated (default: the 8 geared types)")
    b.add_argument("--max-per-type", type=int, default=3000, help="curves per type (default 3000)")
    b.add_argument("--saturate", action="store_true",
                   help="no cap on the curves: each type runs until --patience probe batches in a row add none")
    b.add_argument("--patience", type=int, default=8,
                   help="probe batches (384 probes each) without a new curve that end a type (default 8)")
    b.add_argument("--time-limit", type=float, metavar="S",
                   help="seconds of exploring per type (per task with --shards); a type out of time stops unsaturated")
    b.add_argument("--workers", type=int, default=2,
                   help="worker processes: a dask LocalCluster (or a process pool without dask) (default 2)")
    b.add_argument("--scheduler", metavar="ADDRESS", help="run on this dask.distributed scheduler (docs/atlas.md)")
    b.add_argument("--shards", type=int, default=1, help="exploration tasks per type (default 1)")
    b.add_argument("--radius", type=float, default=None, help="Poisson-disk radius in metric units")
    b.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    b.add_argument("--metric", help="metric JSON from `mechhw metric train` (default: the shipped metric)")
    b.add_argument("--out", help="NPZ to write (default: the user cache, used by `mechhw synthesize`)")
    b.set_defaults(func=_run_db_build)


def _run_db_build(args) -> int:
    from mechhw.jobs.db import build_database

    db, out = build_database(args.types, max_per_type=args.max_per_type, workers=args.workers, seed=args.seed,
                             radius=args.radius, out=args.out, metric_path=args.metric, scheduler=args.scheduler,
                             shards=args.shards, saturate=args.saturate, patience=args.patience,
                             time_limit=args.time_limit)
    for t, s in db.stats.items():
        end = (" (saturated)" if s["saturated"] else f" (not saturated: {s['recent_added']} new curves in the last "
               f"{s['recent_probes']} probes)" if args.saturate else "")
        print(f"{t}: {s['accepted']} curves from {s['probes']} probes ({s['infeasible']} infeasible, "
              f"{s['rejected']} rejected) in {s['seconds']:.1f} s{end}")
    print(f"wrote {len(db)} curves to {out}")
    return 0


def _parse_gearbox(text: str | None):
    from mechhw.errors import InputError

    if text is None:
        return None
    try:
        w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError("<command line>", "--gearbox", f"expected W,H in mm, got {text!r}") from None
    return w, h


def _add_synthesize(sub) -> None:
    p = sub.add_parser("synthesize", help="find and optimize a mechanism whose marker traces a curve")
    p.add_argument("curve", help="target curve: CSV with columns x,y[,phase] (mm) or an SVG (its first path)")
    p.add_argument("--types", nargs="+", help="restrict to these mechanism types")
    p.add_argument("--top", type=int, default=5, help="alternatives to optimize and report (default 5)")
    p.add_argument("--gearbox", help="W,H in mm: discard database mechanisms whose placed extent does not fit "
                   "(default: a square 4 curve spans wide); result.json reports the optimized bounding box")
    p.add_argument("--db", help="motion database NPZ (default: user cache, else the shipped one)")
    p.add_argument("--time-limit", type=float, default=8.0, help="optimization budget in s (default 8)")
    p.add_argument("--method", choices=("trf", "lbfgsb"), default="trf",
                   help="trf: Gauss-Newton on Eq. 2's residuals (default); lbfgsb: the paper's BFGS on Eq. 2")
    p.add_argument("--timing", choices=("pair", "linkage"), default="pair",
                   help="a curve with phases: pair = untimed linkage + a non-circular pair that times it (default); "
                        "linkage = the linkage itself fitted to the timing")
    p.add_argument("--module", type=float, help="tooth module in mm for a geared result: the distance is snapped to "
                                                "integer teeth and the rest re-optimized (default: the module that "
                                                "meshes the optimized distance)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.set_defaults(func=_run_synthesize)


def _run_synthesize(args) -> int:
    from mechhw.jobs.synthesize import synthesize_file

    res, info, files = synthesize_file(args.curve, args.out, types=args.types, top=args.top,
                                       gearbox=_parse_gearbox(args.gearbox), db_path=args.db,
                                       time_limit=args.time_limit, method=args.method, timing=args.timing,
                                       module=args.module)
    b = info["best"]
    t = info["timings_s"]
    print(f"best: {b['type']} rms {b['rms_mm']:.3g} mm, max {b['max_mm']:.3g} mm "
          f"({100 * b['max_per_span']:.2g} % of the {info['target']['span_mm']:.3g} mm span); "
          f"query {1e3 * t['query']:.1f} ms, optimization {t['optimization']:.1f} s")
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


# ----- drive -------------------------------------------------------------------------------
def _add_drive(sub) -> None:
    p = sub.add_parser("drive", help="turn a design's crank with a motor, as its simulation says")
    p.add_argument("design", help="assembly TOML of the design whose crank the motor turns")
    p.add_argument("--device", required=True, help="device TOML (configs/devices/*.toml)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--rpm", type=float, help="constant crank speed (default: min(30, device max_rpm))")
    how.add_argument("--schedule", choices=["constant", "timing", "torque-limited"], default=None,
                     help="timing: play --profile on the motor; torque-limited: fastest within the motor's curve")
    p.add_argument("--profile", help="timing profile CSV (columns input,output in revolutions)")
    p.add_argument("--cycles", type=float, default=1.0, help="crank revolutions (default 1)")
    p.add_argument("--log", default="run.csv", help="run log CSV, written as it goes (default run.csv)")
    p.add_argument("--plot", help="PNG of commanded vs measured phase and predicted vs measured torque")
    p.add_argument("--cal", help="calibration file (CAL.toml from `mechhw calib`) of this device")
    p.set_defaults(func=_run_drive)


def _run_drive(args) -> int:
    from mechhw.jobs.drive import drive, write_plot

    kind = args.schedule or "constant"
    if args.cycles <= 0:
        raise InputError("--cycles", "", f"must be > 0, got {args.cycles}")
    res = drive(args.design, args.device, rpm=args.rpm, kind=kind, cycles=args.cycles, log=args.log,
                profile=args.profile, cal=args.cal)
    if args.plot:
        write_plot(res, args.plot)
    print(res.summary())
    return 0


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="bench-test a motor on a design: torque against crank phase beside the simulation")
    p.add_argument("design", help="assembly TOML whose crank the motor turns")
    p.add_argument("--device", required=True, help="device TOML")
    p.add_argument("--cal", help="calibration file (CAL.toml from `mechhw calib`) of this device")
    p.add_argument("--rpm", default="5,10,20,40", help="comma-separated crank speeds (default 5,10,20,40)")
    p.add_argument("--cycles", type=float, default=2.0, help="crank turns measured per speed (default 2)")
    p.add_argument("--threshold", type=float, help="binding threshold, N m above predicted (default: from the noise)")
    p.add_argument("--out", default="bench", help="report directory: bench.csv, summary.json, PNGs, report.md")
    p.set_defaults(func=_run_bench)


def _run_bench(args) -> int:
    from mechhw.jobs.bench import bench_command

    return bench_command(args.design, args.device, _speeds(args.rpm), args.cycles, args.out, cal=args.cal,
                         threshold_Nm=args.threshold)


# ----- calib --------------------------------------------------------------------------------
def _add_calib(sub) -> None:
    p = sub.add_parser("calib", help="calibrate a device: zero offset, direction, ratio, backlash, torque constant, "
                                     "friction; writes CAL.toml")
    p.add_argument("device", help="device TOML")
    p.add_argument("--design", help="assembly TOML whose crank the motor turns: the known load (servo)")
    p.add_argument("--out", required=True, help="calibration file to write (CAL.toml)")
    p.add_argument("--rpm", default="12,24,36", help="comma-separated crank speeds of the runs (default 12,24,36)")
    p.add_argument("--zero-here", action="store_true",
                   help="jog-and-set: the crank stands at the design's phase 0 now; only the zero offset is measured")
    p.set_defaults(func=_run_calib)


def _speeds(text: str) -> list[float]:
    try:
        rpms = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError("--rpm", "", f"not a comma-separated list of numbers: {text!r}") from None
    if not rpms or min(rpms) <= 0:
        raise InputError("--rpm", "", "give one or more speeds > 0")
    return rpms


def _run_calib(args) -> int:
    from mechhw.jobs.calib import calib_command

    return calib_command(args.device, args.design, args.out, _speeds(args.rpm), zero_here=args.zero_here)


# ----- export -------------------------------------------------------------------------------
def _add_export(sub) -> None:
    p = sub.add_parser("export", help="write a design for another tool")
    kinds = p.add_subparsers(dest="export_kind", metavar="FORMAT", required=True)
    m = kinds.add_parser("mjcf", help="MuJoCo model (MJCF XML, SI units) of a design (docs/mujoco.md)")
    m.add_argument("design", help="assembly TOML")
    m.add_argument("--out", required=True, help="MJCF XML file to write")
    m.add_argument("--check-rpm", type=float, metavar="RPM",
                   help="first compare MuJoCo's crank torque with mechhw's at this speed and print it")
    m.set_defaults(func=_run_export_mjcf)


def _run_export_mjcf(args) -> int:
    from mechhw.jobs.export import export_mjcf

    print(export_mjcf(args.design, args.out, check_rpm=args.check_rpm).summary())
    return 0


# ----- gears -------------------------------------------------------------------------------
def _add_gears(sub) -> None:
    p = sub.add_parser("gears", help="gear design: non-circular timing pairs (paper Sec. 4.3)")
    gsub = p.add_subparsers(dest="gears_command", metavar="ACTION", required=True)
    n = gsub.add_parser("noncircular", help="a non-circular pair from a phase profile; writes pitch.csv, gears.svg, gears.json")
    n.add_argument("profile", help="phase profile CSV: columns alpha1,alpha2 in revolutions ((0,0), (1,1) implied)")
    n.add_argument("--distance", type=float, required=True, help="centre distance A in mm (r1 + r2 = A)")
    n.add_argument("--teeth", type=int, help="tooth count N (default: from --module)")
    n.add_argument("--module", type=float, help="module in mm (default 1.5; with --teeth it must match arc length / (pi N))")
    n.add_argument("--out", default="out", help="output directory (default ./out)")
    n.set_defaults(func=_run_gears_noncircular)
    f = gsub.add_parser("flatten", help="a non-circular pair between motor and crank that minimises the peak motor "
                                        "torque; writes flatten.json, design.toml, pitch.csv, gears.svg, gears.json")
    f.add_argument("design", help="assembly TOML with one driver (the input crank)")
    f.add_argument("--device", required=True, help="device TOML: the motor's torque-speed line")
    f.add_argument("--rpm", type=float, help="motor speed = the crank's average speed (default min(30, max_rpm))")
    f.add_argument("--distance", type=float, help="centre distance of the pair in mm (default 48)")
    f.add_argument("--module", type=float, help="tooth module in mm (default 1.5)")
    f.add_argument("--knots", type=int, default=16, help="spline knots of the profile (default 16)")
    f.add_argument("--out", default="out", help="output directory (default ./out)")
    f.set_defaults(func=_run_gears_flatten)


def _run_gears_noncircular(args) -> int:
    from mechhw.jobs.gears import noncircular

    res = noncircular(args.profile, args.distance, teeth=args.teeth, module=args.module, out=args.out)
    print(res.summary())
    return 0


def _run_gears_flatten(args) -> int:
    from mechhw.jobs.gears import flatten

    res = flatten(args.design, args.device, rpm=args.rpm, distance=args.distance, module=args.module,
                  knots=args.knots, out=args.out)
    print(res.summary())
    return 0


# ----- gui -----------------------------------------------------------------------------------
def _add_gui(sub) -> None:
    p = sub.add_parser("gui", help="the interactive designer (PySide6, docs/gui.md)")
    p.add_argument("file", nargs="?", help="assembly / design TOML to open")
    p.add_argument("--screenshot", metavar="FILE.png", help="render the window with the file loaded to a PNG and exit")
    p.add_argument("--size", default="1440x900", help="window size WxH in px for --screenshot (default 1440x900)")
    p.add_argument("--tab", choices=["sketch", "hardware", "gears", "layers", "metric"], help="side panel to show")
    p.set_defaults(func=_run_gui)


def _run_gui(args) -> int:
    from mechhw.jobs.gui import run

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError("<command line>", "--size", f"expected WxH in px, got {args.size!r}") from None
    return run(args.file, args.screenshot, size=(w, h), tab=args.tab)


# ----- layers --------------------------------------------------------------------------------
def _add_layers(sub) -> None:
    p = sub.add_parser("layers", help="fewest layers, then least pin length, for a layering instance (Sec. 6.2)")
    p.add_argument("instance", help="INSTANCE.json: components, collide pairs, pins with crossed parts (docs/layering.md)")
    p.add_argument("--out", help="result JSON to write (default: print it)")
    p.add_argument("--method", choices=("rc2", "lsu"), default="rc2",
                   help="rc2: RC2 MaxSAT (default); lsu: iterated SAT with a totalizer bound")
    p.set_defaults(func=_run_layers)


def _run_layers(args) -> int:
    from mechhw.jobs.layers import run

    res, text = run(args.instance, args.out, method=args.method)
    if args.out:
        print(f"{res.count} layers, pin length {res.pin_length} ({'proven optimal' if res.optimal else 'not proven'}) "
              f"in {res.seconds:.3f} s; wrote {args.out}")
    else:
        print(text, end="")
    return 0


# ----- design ------------------------------------------------------------------------------
def _add_design(sub) -> None:
    p = sub.add_parser("design", help="design a character's mechanisms and gear train (docs/character-format.md)")
    p.add_argument("character", help="character TOML (configs/characters/*.toml)")
    p.add_argument("--db", help="motion database NPZ (default: user cache, else the shipped one)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.set_defaults(func=_run_design)


def _run_design(args) -> int:
    from mechhw.jobs.design import design_file

    _, info, files = design_file(args.character, args.out, db_path=args.db)
    for c in info["curves"]:
        print(f"{c['name']}: {c['type']} rms {c['rms_mm']:.2f} mm, max {c['max_mm']:.2f} mm "
              f"(span {c['span_mm']:.0f} mm)" + (f", timed rms {c['timed_rms_mm']:.2f} mm" if c["timed"] else ""))
    s = info["statistics"]
    print(f"{s['driving_mechanisms']} driving mechanisms, {s['components']} components, {s['connections']} "
          f"connections, {s['gears']} gears; {info['timings_s']['total']:.1f} s")
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


# ----- build --------------------------------------------------------------------------------
def _add_build(sub) -> None:
    p = sub.add_parser("build", help="printable parts of a character or design: layers, supports, STL/3MF, report "
                                     "(docs/build.md)")
    p.add_argument("file", metavar="CHARACTER_OR_DESIGN", help="character TOML (designed first) or assembly TOML")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.add_argument("--check-phases", type=int, default=72, help="phases of the exact intersection check, a divisor "
                                                                "of 72 (default 72)")
    p.add_argument("--walls", default=None, metavar="SLOTS",
                   help="support-wall slots, e.g. 0,3,7 (0: below the layer stack, k: between layers k-1 and k, "
                        "the layer count: above it); default: a character's [supports], else the fewest that hold "
                        "every shaft")
    p.set_defaults(func=_run_build)


def _run_build(args) -> int:
    from mechhw.jobs.build import build_file

    walls = None
    if args.walls is not None:
        try:
            walls = [int(k) for k in args.walls.split(",") if k.strip()]
        except ValueError:
            raise InputError("<command line>", "--walls",
                             f"must be slot numbers separated by commas, got {args.walls!r}") from None
    res = build_file(args.file, args.out, check_steps=args.check_phases, walls=walls,
                     progress=lambda m: print("- " + m, flush=True))
    print(res.summary())
    print(f"wrote {len(res.files)} files in {args.out}/ (report.md, parts/, assembly.3mf, motion.csv, layers.svg, "
          f"layers.dxf, design.toml, animation.gif) in {res.seconds['total']:.1f} s")
    return 0


# ----- registry ---------------------------------------------------------------------------
ADDERS = [_add_demo, _add_simulate, _add_sim, _add_metric, _add_db, _add_synthesize, _add_drive, _add_bench, _add_calib,
          _add_export, _add_gears, _add_gui, _add_layers, _add_design, _add_build]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mechhw",
        description="Design animated mechanical characters and drive their crank on the bench.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in ADDERS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MechhwError as e:
        print(f"mechhw {args.command}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
