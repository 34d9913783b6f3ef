"""`mechhw sim dxl` in its own process, as users run it, for tests that time the stock SDK.

A simulator thread inside the test process shares its GIL with the SDK's busy-polling
reads; in its own process it has its own interpreter and its own share of the CPU, so a
busy test process cannot starve it.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from tests.fakes.load import load_factor

ROOT = Path(__file__).resolve().parents[2]


class DxlSimProcess:
    """Start ``python -m mechhw.cli sim dxl ARGS``; ``port`` is the pty it prints first.

    ``close()`` sends SIGTERM and returns the exit code (0 when it served without error).
    The waits for the process to end are the idle figures times the machine's load.
    """

    def __init__(self, *args: str, timeout_s: float = 60.0):
        self.proc = subprocess.Popen([sys.executable, "-m", "mechhw.cli", "sim", "dxl", *args], cwd=ROOT,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        line = self.proc.stdout.readline()  # blocks until the server is up (or exits)
        if not line.startswith("port: "):
            self.proc.kill()
            _, err = self.proc.communicate(timeout=timeout_s * load_factor())
            raise RuntimeError(f"mechhw sim dxl did not print its port: {line!r} {err}")
        self.port = line.split(": ", 1)[1].strip()
        self.returncode: int | None = None
        self.stderr = ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> int:
        if self.returncode is None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
            try:
                _, self.stderr = self.proc.communicate(timeout=30 * load_factor())
            except subprocess.TimeoutExpired:
                self.proc.kill()
                _, self.stderr = self.proc.communicate()
            self.returncode = self.proc.returncode
        return self.returncode
