"""`mechhw sim dxl --tcp PORT`: the simulated bus is reached over socket:// by the unmodified driver."""

import subprocess
import sys

import pytest

from tests.fakes.load import load_factor

pytest.importorskip("dynamixel_sdk")


def test_sim_dxl_over_tcp():
    from mechhw.drivers import open_driver
    from mechhw.files.device import config_from_dict
    from mechhw.jobs.calib import device_identity

    p = subprocess.Popen([sys.executable, "-c", "import sys; from mechhw.cli import main; sys.exit(main())",
                          "sim", "dxl", "--tcp", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        first, second = p.stdout.readline(), p.stdout.readline()
        assert first.startswith("port: /dev/pts/") and second.startswith("tcp: socket://127.0.0.1:")
        cfg = config_from_dict({"format": 1, "name": "tcp-xm430", "kind": "dynamixel", "baud": 1_000_000,
                                "port": second.split(":", 1)[1].strip(), "max_rpm": 40.0,
                                # the server is another process: on a busy host its replies come
                                # later, so the margin (3 ms idle) scales with the load
                                "options": {"id": 1, "usb_latency_ms": 0.0, "retries": 5,
                                            "timeout_margin_ms": 3.0 * load_factor()}})
        with open_driver(cfg) as d:
            assert device_identity(d) == ("XM430-W350", "46", "dynamixel:1")
            d.enable()
            t = d.telemetry()
            assert t.current_A is not None and abs(t.velocity_rps) < 1e-9
    finally:
        p.terminate()
        p.wait(10 * load_factor())
