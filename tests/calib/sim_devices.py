"""Device files of simulated XM430s with given [sim] imperfections, for the calib tests."""

from pathlib import Path


def device_file(path: Path, sim: dict, dxl_id: int = 1) -> Path:
    lines = ['format = 1', 'name = "sim-xm430-imperfect"', 'kind = "dynamixel"', 'port = "sim"', 'baud = 1000000',
             'max_rpm = 40.0', 'max_accel = 2.0', 'telemetry_hz = 100.0', '[options]', f'id = {dxl_id}',
             'watchdog_ms = 2000', '[sim]']
    for k, v in sim.items():
        lines.append(f"{k} = {v!r}" if not isinstance(v, list) else
                     f"{k} = [" + ", ".join("{" + ", ".join(f"{a} = {b}" for a, b in x.items()) + "}" for x in v) + "]")
    path.write_text("\n".join(lines) + "\n")
    return path
