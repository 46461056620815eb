"""The one place where scene pixels and controller units meet.

Scenes (maps, images, positions, radii, the scenario TOML) are in **pixels**:
origin at the top-left corner of the map, x to the right, y *down*, points
written (x, y).

The controller works in **normalised units** with ``PX_PER_UNIT = 100``
pixels per unit, so that the paper's dither amplitude a = 0.05 is a 5 px
dither and the paper's gains (a = 0.05, k = 0.05, omega = 80) keep the
dither ripple (2k/a)·V/omega well below a (see README, "Units").

Time is in seconds in both systems. Velocities therefore convert with the
same factor as positions. Signal-field values J are dimensionless and are
defined on normalised positions.
"""

from __future__ import annotations

import numpy as np

PX_PER_UNIT: float = 100.0
"""Pixels per normalised controller unit."""


def px_to_units(value_px):
    """Convert a length, position or velocity from pixels to controller units."""
    return np.asarray(value_px, dtype=float) / PX_PER_UNIT


def units_to_px(value_units):
    """Convert a length, position or velocity from controller units to pixels."""
    return np.asarray(value_units, dtype=float) * PX_PER_UNIT
