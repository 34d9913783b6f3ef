"""Typed errors shared by the library, the CLI and the drivers.

Each carries the facts a user needs to act on it; the CLI prints ``str(err)`` as
one line and exits with ``err.exit_code``.
"""

from __future__ import annotations


class MechhwError(Exception):
    """Base of every error mechhw raises on purpose."""

    exit_code = 1


class InputError(MechhwError):
    """A user file or argument is malformed: names the file and the field."""

    exit_code = 2

    def __init__(self, file: str, field: str, message: str):
        self.file, self.field, self.message = str(file), field, message
        where = f"{self.file}: {field}" if field else self.file
        super().__init__(f"{where}: {message}")


class MissingExtra(MechhwError):
    """An optional dependency is not installed."""

    exit_code = 2

    def __init__(self, module: str, extra: str):
        self.module, self.extra = module, extra
        super().__init__(f"this feature needs '{module}': pip install 'mechhw[{extra}]'")


def require(module: str, extra: str):
    """Import an optional dependency or raise MissingExtra naming the pip extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise MissingExtra(module, extra) from e


class AssemblyError(MechhwError):
    """An assembly cannot be simulated (the diagnosis is in the message)."""

    exit_code = 3


class OverConstrained(AssemblyError):
    """Constraints contradict each other: 1/2 C^T C has a non-zero minimum."""

    def __init__(self, residual: float, connections: list[str], phase: float | None = None):
        self.residual, self.connections, self.phase = residual, connections, phase
        at = "" if phase is None else f" at phase {phase:.4f}"
        super().__init__(
            f"over-constrained{at}: constraints cannot all hold (residual {residual:.3g}); "
            f"most violated: {', '.join(connections) or '?'}"
        )


class UnderConstrained(AssemblyError):
    """The input driver does not determine the whole assembly (rank-deficient Jacobian)."""

    def __init__(self, free: list[str]):
        self.free = free
        super().__init__(
            f"under-constrained: {len(free)} degree(s) of freedom not fixed by the driver: "
            + "; ".join(free)
        )


class LockUp(AssemblyError):
    """The assembly cannot be assembled (or reaches a dead point) at some phase."""

    def __init__(self, phase: float, detail: str = ""):
        self.phase, self.detail = phase, detail
        super().__init__(
            f"lock-up at phase {phase:.4f} rev: the mechanism cannot move past this point"
            + (f" ({detail})" if detail else "")
        )


class DeviceError(MechhwError):
    """A motor device failed; the motor has been stopped and the log kept."""

    exit_code = 4

    def __init__(self, device: str, message: str):
        self.device, self.message = device, message
        super().__init__(f"{device}: {message}")


class DeviceTimeout(DeviceError):
    """The device did not answer in time."""


class DeviceFault(DeviceError):
    """The device reported a fault (overload, overheat, reset, ...)."""


class PortLost(DeviceError):
    """The serial port vanished mid-run."""


class FabricationError(MechhwError):
    """A design cannot be turned into printable parts (names the part, pin or layer)."""

    exit_code = 3


class DesignError(MechhwError):
    """A character cannot be designed: names the curve, gear pair or part and why."""

    exit_code = 3


class GearError(MechhwError):
    """Gears cannot be made as asked: names the gear (or pair) and the constraint or field that binds."""

    exit_code = 3

    def __init__(self, where: str, constraint: str, message: str):
        self.where, self.constraint, self.message = where, constraint, message
        super().__init__(f"{where}: {constraint}: {message}")


class GearTrainError(GearError):
    """A pair of gears could not be connected by a gear train (the binding constraint is named)."""

    def __init__(self, pair: tuple[str, str], constraint: str, message: str):
        self.pair = tuple(pair)
        super().__init__(f"gear pair {pair[0]} -> {pair[1]}", constraint, message)


class ProfileError(GearError, ValueError):
    """A phase profile or non-circular pair is not realisable (not increasing, teeth that do not fit)."""

    exit_code = 2


class LayeringInfeasible(MechhwError):
    """No collision-free layer assignment exists, whatever the layer count (paper Sec. 6.2)."""

    exit_code = 3

    def __init__(self, n: int, detail: str = ""):
        self.n = n
        super().__init__(f"no collision-free layering exists: unsatisfiable even with one layer per "
                         f"component ({n}){': ' + detail if detail else ''}")
