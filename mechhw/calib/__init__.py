"""Calibration and bench figures: the motor measured against what the simulation predicts.

``servo``: zero offset, direction, ratio, backlash, torque constant and friction of a servo
from constant-speed runs against a design's known load. ``stepper``: index homing and a
one-turn check. ``analysis``: measured against predicted torque over the cycle (correlation,
largest deviation, binding windows, margin to the motor's torque-speed line). The runs and
files are ``mechhw.jobs.calib`` and ``mechhw.jobs.bench``.
"""
