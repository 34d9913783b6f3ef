"""Every bundled character designed once per test session, shared by the design and build tests.

The time limit is out of reach, so only the optimizer's iteration caps stop it and the designs
repeat from run to run.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHARACTERS = ROOT / "configs" / "characters"
BUNDLED = ("pushing_man", "ema_walk", "froggy")
TEST_TIME_LIMIT = 600.0  # s per curve: never reached

_DESIGNS: dict = {}


def designed(name: str, tmp_path_factory):
    """(drivetrain.Design, directory holding design.toml / design.json) of the bundled character ``name``."""
    if name not in _DESIGNS:
        from mechhw.jobs.design import design_file

        out = tmp_path_factory.mktemp(f"design_{name}")
        des, _, _ = design_file(CHARACTERS / f"{name}.toml", out, progress=False, time_limit=TEST_TIME_LIMIT)
        _DESIGNS[name] = (des, out)
    return _DESIGNS[name]
