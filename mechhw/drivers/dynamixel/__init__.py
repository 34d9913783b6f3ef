"""Dynamixel X-series servo: the driver (dynamixel-sdk on the wire), its control tables
(data shared with the simulator), the Protocol 2.0 codec and the typed device options."""

from mechhw.drivers.dynamixel.driver import DynamixelDriver
from mechhw.drivers.dynamixel.options import TORQUE_CONSTANT_NM_PER_A, DynamixelOptions, parse_options
from mechhw.drivers.dynamixel.protocol import PositionUnwrapper

__all__ = ["DynamixelDriver", "DynamixelOptions", "PositionUnwrapper", "TORQUE_CONSTANT_NM_PER_A", "parse_options"]
