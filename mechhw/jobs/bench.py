"""`mechhw bench`: constant-speed runs of a design at several speeds, each compared with
the simulation; writes the run logs, ``bench.json`` and ``bench.png`` into ``out``.

The figures are ``calib.bench``'s, the picture ``render.drive``'s; each run log is
written row by row as the motor turns (a fault keeps every row up to it), the report
files at the end in one atomic write.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from mechhw.calib.bench import BenchRow, bench_row, cruise
from mechhw.drivers.base import DeviceConfig
from mechhw.errors import InputError
from mechhw.files.atomic import write_all
from mechhw.files.device import load_device_config
from mechhw.jobs.drive import DriveResult, drive

__all__ = ["bench", "write_report"]


def bench(design, device, rpms=(10.0, 20.0, 30.0), cycles: float = 2.0, out=None) -> list[BenchRow]:
    """Constant-speed runs at each rpm, compared with the prediction; optional report in ``out``."""
    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    rows, runs = [], []
    for rpm in rpms:
        log = Path(out) / f"run_{rpm:g}rpm.csv" if out else None
        res = drive(design, cfg, rpm=rpm, cycles=cycles, log=log)
        row = bench_row(res, rpm)
        if row is None:
            raise InputError("--cycles", "", f"{cycles} cycles at {rpm} rpm leave no cruise phase to measure")
        rows.append(row)
        runs.append(res)
    if out:
        write_report(Path(out), cfg, rows, runs)
    return rows


def write_report(out: Path, cfg: DeviceConfig, rows: list[BenchRow], runs: list[DriveResult]) -> list[Path]:
    """``out/bench.json`` (the rows) and ``out/bench.png`` (measured against predicted torque)."""
    from mechhw.render.drive import bench_plot

    data = {"device": cfg.name, "runs": [dataclasses.asdict(r) for r in rows]}
    masks = [cruise(res) for res in runs]
    png = bench_plot(cfg.name, [r.rpm for r in rows], [res.torque_pred[m] for res, m in zip(runs, masks)],
                     [res.torque_meas[m] for res, m in zip(runs, masks)])
    return write_all({out / "bench.json": json.dumps(data, indent=2).encode(), out / "bench.png": png})
