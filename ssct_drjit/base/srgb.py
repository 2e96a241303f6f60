"""The sRGB transfer curve: linear -> sRGB encoding (the OETF), one definition for every image."""
from __future__ import annotations

import numpy as np


def srgb_encode(x: np.ndarray) -> np.ndarray:
    """sRGB-encode linear values already clipped to [0, 1] (numpy; keeps float32 as float32)."""
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
