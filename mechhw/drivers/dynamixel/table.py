"""X-series control tables as data (XM430-W350 model 1020, XL430-W250 model 1060).

One table serves the simulator (memory layout, access rules, ranges) and the driver
(addresses, sizes, unit conversions, motor specs). Source: the ROBOTIS e-Manual pages of
the two models (Protocol 2.0 firmware); items the project does not use are left out and
read back as zero.

Access rules modelled: ``R`` items refuse writes (access error 7); EEPROM items (address
< 64) are writable only with Torque Enable = 0 (access error 7); values outside the
item's fixed range give a data range error (4); goal values outside the limit set by
another item (``limit`` = that item's name, symmetric ±limit or [min item, max item])
give a data limit error (6).
"""

from __future__ import annotations

import dataclasses
import math

EEPROM_END = 64  # addresses below this are EEPROM


@dataclasses.dataclass(frozen=True)
class Item:
    """One control-table item. ``lo``/``hi`` in raw device units (None: no check)."""

    name: str
    addr: int
    size: int
    access: str  # "R" or "RW"
    default: int = 0
    lo: int | None = None
    hi: int | None = None
    signed: bool = False
    limit: str | tuple[str, str] | None = None  # symmetric limit item, or (min item, max item)

    @property
    def eeprom(self) -> bool:
        return self.addr < EEPROM_END

    def encode(self, value: int) -> bytes:
        return int(value).to_bytes(self.size, "little", signed=self.signed)

    def decode(self, raw: bytes) -> int:
        return int.from_bytes(raw, "little", signed=self.signed)


@dataclasses.dataclass(frozen=True)
class MotorSpec:
    """Datasheet figures at the output shaft (after the gearbox), SI units.

    ``stall_torque_Nm``/``stall_current_A`` and ``no_load_rpm`` are at ``rated_voltage_V``;
    ``rotor_inertia`` is the motor rotor's inertia in kg m^2 (reflected as ``× gear_ratio²``).
    """

    stall_torque_Nm: float
    stall_current_A: float
    no_load_rpm: float
    rated_voltage_V: float
    gear_ratio: float
    rotor_inertia: float = 1.0e-7
    no_load_current_A: float = 0.0
    has_current_sensor: bool = True


@dataclasses.dataclass(frozen=True)
class Model:
    """A servo model: number, control table, unit scales and motor spec."""

    name: str
    number: int
    items: tuple[Item, ...]
    spec: MotorSpec
    modes: tuple[int, ...]
    current_unit_A: float | None  # Present/Goal Current LSB (None: model has no current sense)
    firmware: int = 46

    # unit scales shared by the X series
    position_per_rev: int = 4096
    velocity_unit_rpm: float = 0.229
    accel_unit_rpm2: float = 214.577
    voltage_unit_V: float = 0.1
    pwm_max: int = 885
    watchdog_unit_s: float = 0.020

    def __post_init__(self):
        object.__setattr__(self, "_by_name", {it.name: it for it in self.items})

    def item(self, name: str) -> Item:
        try:
            return self._by_name[name]  # type: ignore[attr-defined]
        except KeyError:
            raise KeyError(f"{self.name} has no control-table item {name!r}") from None

    def has(self, name: str) -> bool:
        return name in self._by_name  # type: ignore[attr-defined]

    @property
    def table_size(self) -> int:
        return max(it.addr + it.size for it in self.items)

    def items_at(self, addr: int, length: int) -> list[Item]:
        """Items overlapping ``[addr, addr+length)``, in address order."""
        end = addr + length
        return sorted((it for it in self.items if it.addr < end and it.addr + it.size > addr), key=lambda i: i.addr)

    # ----- unit conversions (device <-> SI) ---------------------------------------------
    def rev_from_ticks(self, ticks: float) -> float:
        return ticks / self.position_per_rev

    def ticks_from_rev(self, rev: float) -> int:
        return int(round(rev * self.position_per_rev))

    def rps_from_velocity(self, raw: float) -> float:
        return raw * self.velocity_unit_rpm / 60.0

    def velocity_from_rps(self, rps: float) -> int:
        return int(round(rps * 60.0 / self.velocity_unit_rpm))

    def rps2_from_accel(self, raw: float) -> float:
        return raw * self.accel_unit_rpm2 / 3600.0

    def accel_from_rps2(self, rps2: float) -> int:
        return int(math.ceil(rps2 * 3600.0 / self.accel_unit_rpm2))


def _common_eeprom(number, *, vmax_def, vmin_def, vlo, vhi, vel_lim, temp_lim) -> list[Item]:
    return [
        Item("Model Number", 0, 2, "R", number),
        Item("Model Information", 2, 4, "R", 0),
        Item("Firmware Version", 6, 1, "R", 46),
        Item("ID", 7, 1, "RW", 1, 0, 252),
        Item("Baud Rate", 8, 1, "RW", 1, 0, 7),
        Item("Return Delay Time", 9, 1, "RW", 250, 0, 254),
        Item("Drive Mode", 10, 1, "RW", 0, 0, 13),
        Item("Operating Mode", 11, 1, "RW", 3, 0, 16),
        Item("Secondary ID", 12, 1, "RW", 255, 0, 255),
        Item("Protocol Type", 13, 1, "RW", 2, 1, 2),
        Item("Homing Offset", 20, 4, "RW", 0, -1044479, 1044479, signed=True),
        Item("Moving Threshold", 24, 4, "RW", 10, 0, 1023),
        Item("Temperature Limit", 31, 1, "RW", temp_lim, 0, 100),
        Item("Max Voltage Limit", 32, 2, "RW", vmax_def, vlo, vhi),
        Item("Min Voltage Limit", 34, 2, "RW", vmin_def, vlo, vhi),
        Item("PWM Limit", 36, 2, "RW", 885, 0, 885),
        Item("Velocity Limit", 44, 4, "RW", vel_lim, 0, 1023),
        Item("Max Position Limit", 48, 4, "RW", 4095, 0, 4095),
        Item("Min Position Limit", 52, 4, "RW", 0, 0, 4095),
        Item("Shutdown", 63, 1, "RW", 52, 0, 255),
    ]


def _common_ram(*, vi, vp, pd, pi, pp) -> list[Item]:
    return [
        Item("Torque Enable", 64, 1, "RW", 0, 0, 1),
        Item("LED", 65, 1, "RW", 0, 0, 1),
        Item("Status Return Level", 68, 1, "RW", 2, 0, 2),
        Item("Registered Instruction", 69, 1, "R", 0),
        Item("Hardware Error Status", 70, 1, "R", 0),
        Item("Velocity I Gain", 76, 2, "RW", vi, 0, 16383),
        Item("Velocity P Gain", 78, 2, "RW", vp, 0, 16383),
        Item("Position D Gain", 80, 2, "RW", pd, 0, 16383),
        Item("Position I Gain", 82, 2, "RW", pi, 0, 16383),
        Item("Position P Gain", 84, 2, "RW", pp, 0, 16383),
        Item("Feedforward 2nd Gain", 88, 2, "RW", 0, 0, 16383),
        Item("Feedforward 1st Gain", 90, 2, "RW", 0, 0, 16383),
        Item("Bus Watchdog", 98, 1, "RW", 0, 0, 127),
        Item("Goal PWM", 100, 2, "RW", 0, signed=True, limit="PWM Limit"),
        Item("Goal Velocity", 104, 4, "RW", 0, signed=True, limit="Velocity Limit"),
        Item("Profile Acceleration", 108, 4, "RW", 0, 0, 32767),
        Item("Profile Velocity", 112, 4, "RW", 0, 0, 32767),
        Item("Goal Position", 116, 4, "RW", 0, signed=True, limit=("Min Position Limit", "Max Position Limit")),
        Item("Realtime Tick", 120, 2, "R", 0),
        Item("Moving", 122, 1, "R", 0),
        Item("Moving Status", 123, 1, "R", 0),
        Item("Present PWM", 124, 2, "R", 0, signed=True),
        Item("Present Velocity", 128, 4, "R", 0, signed=True),
        Item("Present Position", 132, 4, "R", 0, signed=True),
        Item("Velocity Trajectory", 136, 4, "R", 0, signed=True),
        Item("Position Trajectory", 140, 4, "R", 0, signed=True),
        Item("Present Input Voltage", 144, 2, "R", 120),
        Item("Present Temperature", 146, 1, "R", 25),
    ]


XM430_W350 = Model(
    name="XM430-W350",
    number=1020,
    items=tuple(
        _common_eeprom(1020, vmax_def=160, vmin_def=95, vlo=95, vhi=160, vel_lim=200, temp_lim=80)
        + [Item("Current Limit", 38, 2, "RW", 1193, 0, 1193)]
        + _common_ram(vi=1920, vp=100, pd=0, pi=0, pp=800)
        + [
            Item("Goal Current", 102, 2, "RW", 0, signed=True, limit="Current Limit"),
            Item("Present Current", 126, 2, "R", 0, signed=True),
        ]
    ),
    spec=MotorSpec(
        stall_torque_Nm=4.1, stall_current_A=2.3, no_load_rpm=46.0, rated_voltage_V=12.0,
        gear_ratio=353.5, rotor_inertia=1.0e-7, no_load_current_A=0.0,
    ),
    modes=(0, 1, 3, 4, 5, 16),
    current_unit_A=0.00269,
)

XL430_W250 = Model(
    name="XL430-W250",
    number=1060,
    items=tuple(
        _common_eeprom(1060, vmax_def=140, vmin_def=60, vlo=60, vhi=140, vel_lim=265, temp_lim=72)
        + _common_ram(vi=1000, vp=100, pd=4000, pi=0, pp=640)
        + [Item("Present Load", 126, 2, "R", 0, signed=True)]  # 0.1 % of stall torque
    ),
    spec=MotorSpec(
        stall_torque_Nm=1.5, stall_current_A=1.4, no_load_rpm=61.0, rated_voltage_V=12.0,
        gear_ratio=258.5, rotor_inertia=0.6e-7, has_current_sensor=False,
    ),
    modes=(1, 3, 4, 16),
    current_unit_A=None,
)

MODELS: dict[str, Model] = {m.name: m for m in (XM430_W350, XL430_W250)}
MODELS_BY_NUMBER: dict[int, Model] = {m.number: m for m in MODELS.values()}

BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}

# Operating Mode values
MODE_CURRENT = 0
MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
MODE_CURRENT_POSITION = 5
MODE_PWM = 16

# Hardware Error Status bits -> (short name, what it means for the user)
HW_ERRORS = {
    0: ("input voltage", "supply voltage outside Min/Max Voltage Limit (addr 32-35): check the power supply"),
    2: ("overheating", "internal temperature above Temperature Limit (addr 31): let it cool, reduce the load or duty"),
    3: ("motor encoder", "the motor encoder stopped working: the servo needs service"),
    4: ("electrical shock", "electrical shock on the circuit or insufficient power to run the motor"),
    5: ("overload", "sustained load above the servo's maximum output: the crank is jammed or the mechanism needs more torque than the servo gives"),
}


def explain_hw_error(bits: int) -> list[str]:
    """Hardware Error Status (addr 70) in words, one string per set bit."""
    out = []
    for b in range(8):
        if bits & (1 << b):
            name, text = HW_ERRORS.get(b, (f"bit {b}", "undocumented hardware error bit"))
            out.append(f"{name}: {text}")
    return out


def model_by_name(name: str) -> Model:
    try:
        return MODELS[name]
    except KeyError:
        raise KeyError(f"unknown Dynamixel model {name!r}; known: {', '.join(MODELS)}") from None
