"""mechhw: design animated mechanical characters and drive their crank on the bench.

The public API (docs/api.md); everything is imported on first use, so ``import mechhw``
loads nothing heavy:

- ``load_assembly(path)``, ``save_assembly(assembly, path)``: assembly TOML files;
- ``compile_assembly(assembly)``: the flat-array ``Model`` the solver works on;
- ``simulate(assembly_or_model, steps=360)``: a ``Trajectory`` over one input cycle
  (``.marker(name)`` (T, 3) mm, ``.state(component)`` (T, 6) mm / rad);
- ``solve(model, phases)``: every member of a batched model at ``phases`` (T,) rev;
- ``mechanisms``: the registry of parameterized mechanism types (``mechanisms.TYPES``,
  ``mechanisms.get(name)``) and ``simulate_type(name, params=None, steps=100)``: B members
  of a type (built-in, or defined in a file) from a (B, k) parameter matrix;
- ``synthesize(target, db=None, ...)``: query the motion database and optimize;
- ``open_driver(device)``: a ``CrankDriver`` for a device file or config.

Core design code needs only numpy and scipy; hardware features import their extras
where used.
"""

from __future__ import annotations

import os as _os

# mechhw's linear algebra is many small batched problems (a QR of a Jacobian of a few hundred
# columns per phase): a BLAS thread pool only adds contention, and beside other busy processes
# it is many times slower (a 201 x 201 QR: 4.8 ms on one OpenBLAS thread, 247 ms on two, on a
# 2-core machine with two other processes running). One BLAS thread, unless the environment
# sets another count; it takes effect when mechhw is imported before numpy (the CLI, the
# designer and the tests are), and in every process started from one that imported mechhw.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"

__all__ = ["compile_assembly", "load_assembly", "mechanisms", "open_driver", "save_assembly", "simulate",
           "simulate_type", "solve", "synthesize"]


def load_assembly(path):
    """Read and validate an assembly TOML file (InputError naming file and field)."""
    from mechhw.files.assembly import load_assembly as _load

    return _load(path)


def save_assembly(assembly, path):
    """Write ``assembly`` as TOML to ``path`` atomically; returns nothing."""
    from mechhw.files.assembly import write_assembly

    write_assembly(assembly, path)


def compile_assembly(assembly):
    """Compile an Assembly once into the solver's flat arrays (a ``Model``, batch 1)."""
    from mechhw.design.model import compile_assembly as _compile

    return _compile(assembly)


def simulate(assembly_or_model, steps: int = 360, phases=None):
    """Solve an Assembly or Model at ``phases`` (T,) rev (default k / steps): a Trajectory
    with ``phases`` (T,), ``states`` (T, N, 6) mm / rad, ``markers`` (T, M, 3) mm."""
    from mechhw.design.solver import simulate as _simulate

    return _simulate(assembly_or_model, phases, steps=steps)


def solve(model, phases):
    """Solve every member of ``model`` (batch B) at ``phases`` (T,) rev: a BatchResult with
    states (B, T, N, 6), markers (B, T, M, 3) and a per-member ``ok`` mask."""
    from mechhw.design.solver import solve as _solve

    return _solve(model, phases)


def simulate_type(name, params=None, steps: int = 100):
    """Simulate B members of a mechanism type at once, with no Assembly per member.

    ``name``: a built-in type (``mechanisms.get``) or a type file (``*.toml``,
    docs/mechanism-types.md); ``params`` (B, k) in the type's parameter order, mm and rad
    (default: the type's default, B = 1). Returns a TypeResult: ``markers`` (B, T, M, 3) mm,
    ``states`` (B, T, N, 3) (x, y, alpha), ``ok`` (B,); a member that does not assemble is
    NaN with ``ok`` False, never raised."""
    from mechhw.files.mechanism_type import find_type

    typ = find_type(name)
    return typ.simulate(typ.default[None] if params is None else params, steps)


def synthesize(target, db=None, **kw):
    """Find and optimize mechanisms whose marker traces ``target``: a curve file path (CSV or
    SVG) or points (m, 2) mm. ``db``: a MotionDatabase (default: the user's, else the shipped
    one). Keywords as ``mechhw.design.synthesis.synthesize``; returns a SynthesisResult."""
    import os

    from mechhw.design.synthesis import synthesize as _synthesize
    from mechhw.files import database

    if isinstance(target, (str, os.PathLike)):
        from mechhw.files.target import load_target

        t = load_target(target)
        kw.setdefault("timing", t.timing)
        kw.setdefault("phases", t.phases)
        target = t.points
    return _synthesize(target, database.default_database() if db is None else db, **kw)


def open_driver(device, **kw):
    """Open the CrankDriver for a device file path or a DeviceConfig (see docs/drive.md)."""
    from mechhw.drivers import open_driver as _open

    return _open(device, **kw)


def __getattr__(name):
    if name == "mechanisms":
        import importlib

        return importlib.import_module("mechhw.design.mechanisms")
    raise AttributeError(f"module 'mechhw' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | {"mechanisms"})
