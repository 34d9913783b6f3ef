"""Host side of the mechhw stepper controller: link, clock sync, step planning, driver."""

from mechhw.drivers.stepper.clock import ClockCheck, ClockSync
from mechhw.drivers.stepper.driver import MoveProfile, StepperDriver
from mechhw.drivers.stepper.link import Link
from mechhw.drivers.stepper.options import StepperOptions, parse_options
from mechhw.drivers.stepper.steps import Segment, compress, step_times

__all__ = ["ClockCheck", "ClockSync", "Link", "MoveProfile", "Segment", "StepperDriver", "StepperOptions", "compress",
           "parse_options", "step_times"]
