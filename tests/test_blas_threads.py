"""`import mechhw` and the BLAS thread count (mechhw/__init__.py).

Truth: the thread count numpy's OpenBLAS itself reports (its ``*get_num_threads*`` entry,
found in the library the interpreter has mapped), in a fresh interpreter.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

# prints the environment's count and the count of every OpenBLAS library numpy has loaded
PROBE = """
import os, ctypes, mechhw, numpy
libs = sorted({l.split()[-1] for l in open('/proc/self/maps') if 'openblas' in l.lower() and '.so' in l})
counts = []
for path in libs:
    lib = ctypes.CDLL(path)
    for name in ('scipy_openblas_get_num_threads64_', 'scipy_openblas_get_num_threads', 'openblas_get_num_threads64_',
                 'openblas_get_num_threads'):
        if hasattr(lib, name):
            counts.append(getattr(lib, name)())
            break
print(os.environ['OPENBLAS_NUM_THREADS'], *counts)
"""


def _run(extra: dict) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**env, **extra}, capture_output=True, text=True,
                         check=True)
    return out.stdout.split()


@pytest.mark.skipif(sys.platform != "linux" or "openblas" not in str(np.show_config(mode="dicts")).lower(),
                    reason="reads /proc/self/maps for numpy's OpenBLAS")
def test_import_leaves_one_blas_thread_unless_told_otherwise():
    got = _run({})
    assert got[0] == "1" and len(got) >= 2 and all(c == "1" for c in got[1:]), got
    got = _run({"OPENBLAS_NUM_THREADS": "2"})  # the environment's own count is kept
    assert got[0] == "2" and all(c == "2" for c in got[1:]), got
