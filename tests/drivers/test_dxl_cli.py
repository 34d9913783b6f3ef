"""`mechhw sim dxl` as a separate process, talked to by the stock SDK."""

import math
import os
import signal
import subprocess
import sys

import pytest

from tests.fakes.load import load_factor

sdk = pytest.importorskip("dynamixel_sdk")


def test_sim_cli_prints_port_first_and_serves_until_sigterm(tmp_path):
    csv_path = tmp_path / "torque.csv"
    csv_path.write_text("phase,torque_Nm\n0.0,0.1\n0.5,0.3\n")
    env = dict(os.environ, PYTHONUNBUFFERED="0")
    p = subprocess.Popen([sys.executable, "-m", "mechhw.cli", "sim", "dxl", "--id", "3", "--id", "4",
                          "--load", str(csv_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        first = p.stdout.readline()
        assert first.startswith("port: /dev/pts/"), first
        port = sdk.PortHandler(first.split(": ", 1)[1].strip())
        assert port.openPort()
        ph = sdk.PacketHandler(2.0)
        for dxl_id in (3, 4):
            for _ in range(math.ceil(3 * load_factor())):  # a loaded host may miss the SDK's timeout
                model, result, _ = ph.ping(port, dxl_id)
                if result == sdk.COMM_SUCCESS:
                    break
            assert (model, result) == (1020, sdk.COMM_SUCCESS)
        port.closePort()
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=10 * load_factor())
    assert p.returncode == 0, err


def test_sim_cli_bad_load_is_one_line_input_error(tmp_path):
    bad = tmp_path / "t.csv"
    bad.write_text("angle,torque\n0,1\n")
    r = subprocess.run([sys.executable, "-m", "mechhw.cli", "sim", "dxl", "--load", str(bad)],
                       capture_output=True, text=True, timeout=30 * load_factor())
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "torque_Nm" in r.stderr
