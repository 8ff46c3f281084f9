"""Joint sensors of the motor boards (ROS-free): potentiometers and end-of-course micro switches.

Potentiometer: reading = clip(angle + N(0, noise_std)) quantised by the MSP430F149's ADC
(``adc_bits`` = 12) over the pot's electrical span (300 degrees, centred on the joint zero).

Micro switches: two per channel, closed within ``tolerance`` of each end of the joint's course
(the URDF limits). ``state`` is -1 (lower switch closed), +1 (upper closed) or 0. The board wires
them into the H-bridge enable: ``gate`` zeroes a duty that would drive further into a closed
switch, while driving away from it stays possible.
"""

from __future__ import annotations

import math

import numpy as np

POT_SPAN = math.radians(300.0)


class Potentiometers:
    def __init__(self, n: int, noise_std: float = 0.002, adc_bits: int = 12, span: float = POT_SPAN,
                 rng: np.random.Generator | None = None):
        if noise_std < 0 or not 1 <= adc_bits <= 24 or span <= 0:
            raise ValueError('potentiometer: noise_std >= 0, 1 <= adc_bits <= 24, span > 0')
        self.n, self.noise_std, self.span = n, float(noise_std), float(span)
        self.levels = 2 ** int(adc_bits) - 1
        self.lsb = self.span / self.levels
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def read(self, angles) -> np.ndarray:
        x = np.asarray(angles, float)
        if self.noise_std > 0:
            x = x + self.rng.normal(0.0, self.noise_std, x.shape)
        code = np.clip(np.rint((x + self.span / 2) / self.lsb), 0, self.levels)
        return code * self.lsb - self.span / 2


class MicroSwitches:
    def __init__(self, lower, upper, tolerance: float = 0.01):
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        if np.any(self.upper - self.lower <= 2 * tolerance):
            raise ValueError('micro switches: each course must be longer than twice the tolerance')
        self.tolerance = float(tolerance)

    def state(self, angles) -> np.ndarray:
        q = np.asarray(angles, float)
        return np.where(q <= self.lower + self.tolerance, -1.0, np.where(q >= self.upper - self.tolerance, 1.0, 0.0))

    @staticmethod
    def gate(duty, state) -> np.ndarray:
        d = np.asarray(duty, float)
        s = np.asarray(state, float)
        blocked = ((s < 0) & (d < 0)) | ((s > 0) & (d > 0))
        return np.where(blocked, 0.0, d)
