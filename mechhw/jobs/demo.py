"""`mechhw demo`: the main job end to end on bundled examples, offline, no hardware.

Each stage writes into its own folder of ``out``: ``simulate/``, ``synthesize/``, ``drive/``, ``build/``.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

from mechhw.progress import stage

__all__ = ["example", "run"]

# the character `mechhw demo` designs and builds: the bundled character of the checkout with the
# fewest components (froggy: 3 driving mechanisms, its gear box inside the body)
BUILD = Path(__file__).resolve().parents[2] / "configs" / "characters" / "froggy.toml"
BUILD_RPM = 10.0  # the built character on the simulated servo: one cycle at this speed


_SERVO = {"format": 1, "name": "demo-sim-xm430", "kind": "dynamixel", "port": "sim", "baud": 1_000_000,
          "max_rpm": 40.0, "max_accel": 2.0, "telemetry_hz": 100.0,
          "options": {"id": 1, "model": "XM430-W350", "watchdog_ms": 600}}


def example(name: str) -> Path:
    """Path of a bundled example file (``mechhw/examples/<name>``)."""
    return Path(str(resources.files("mechhw") / "examples" / name))


def run(out, clock=time.perf_counter) -> int:
    """Run every stage into ``out``; prints one summary line per stage. Returns 0."""
    from mechhw.drivers.base import VirtualClock

    out = Path(out)
    t0 = clock()
    with stage("simulate the bundled four-bar leg"):
        from mechhw.jobs.simulate import simulate_file

        res = simulate_file(example("fourbar.toml"), steps=360, rpm=10.0, out=out / "simulate", gif=True)
        print("  " + res.summary())
    with stage("synthesize a mechanism for a sketched curve"):
        from mechhw.jobs.synthesize import synthesize_file

        _, info, files = synthesize_file(example("target_curve.csv"), out / "synthesize", top=3)
        b = info["best"]
        print(f"  best {b['type']}: rms {b['rms_mm']:.3g} mm, max {b['max_mm']:.3g} mm over a "
              f"{info['target']['span_mm']:.3g} mm curve; wrote " + ", ".join(str(f) for f in files))
    with stage("calibrate the simulated XM430 servo against a known load (a 1 kg weighted crank)"):
        from mechhw.files.device import config_from_dict
        from mechhw.jobs.calib import calibrate

        servo = config_from_dict(_SERVO, "<demo>")
        d = out / "drive"
        # the simulated servo runs in simulated time: waits cost no real time (drivers.base.VirtualClock)
        cal = calibrate(servo, design=example("weighted_crank.toml"), out=d / "cal.toml", clock=VirtualClock())
        print(f"  Kt {cal.torque_constant_Nm_per_A:.3f} N m/A, coulomb {cal.coulomb_friction_Nm:.4f} N m, "
              f"viscous {cal.viscous_friction_Nm_s:.4f} N m s, zero {cal.zero_offset_deg:.2f} deg; wrote {d / 'cal.toml'}")
    with stage("drive the four-bar's crank on the calibrated simulated servo (3 cycles at 30 rpm)"):
        from mechhw.jobs.drive import drive
        from mechhw.render.drive import run_plot
        from mechhw.files.atomic import write_bytes

        # the prediction now includes the calibrated motor friction: both sides at the motor shaft
        res = drive(example("fourbar.toml"), servo, rpm=30.0, cycles=3, log=d / "run.csv", cal=d / "cal.toml",
                    clock=VirtualClock())
        write_bytes(d / "run.png", run_plot(res))
        print("  " + res.summary() + f", plot {d / 'run.png'}")
    with stage(f"design and build the character {BUILD.stem} into printable parts, then drive it on the "
               "simulated servo turning its MuJoCo model"):
        from mechhw.jobs.build import build_file

        b = out / "build"
        res = build_file(BUILD, b, check_steps=8, progress=lambda m: print("  " + m))
        print("  " + res.summary())
        print(f"  report {b / 'report.md'}, parts in {b / 'parts'}/, motion {b / 'motion.csv'}, "
              f"animation {b / 'animation.gif'}")
        # as for the four-bar, the servo simulator turns the built design's MuJoCo model
        # (export.world_for_design: its gear train as joint couplings, its loops closed by connect)
        run = drive(b / "design.toml", servo, rpm=BUILD_RPM, cycles=1, log=b / "drive" / "run.csv",
                    cal=d / "cal.toml", clock=VirtualClock())
        write_bytes(b / "drive" / "run.png", run_plot(run))
        print("  " + run.summary() + f", plot {b / 'drive' / 'run.png'}")
    print(f"demo done in {clock() - t0:.1f} s: outputs in {out}/")
    return 0
