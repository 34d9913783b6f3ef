"""Gears (paper Sec. 4.3, 6.1): involute spur gears, non-circular pairs for timing, gear trains.

numpy/scipy only. ``involute`` holds spur-gear geometry and printable tooth outlines,
``noncircular`` the phase profile and pitch curves of a timing pair, ``train`` the gear
trains that connect driving gears to the one input driver, ``bevel`` straight bevel pairs
on intersecting axes.
"""
