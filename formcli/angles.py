"""Angle helpers (radians)."""

from __future__ import annotations

import numpy as np


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (rad) to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def unwrap_near(angle: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Shift ``angle`` by whole turns so that each entry lies within pi of ``near``."""
    return near + wrap(angle - near)
