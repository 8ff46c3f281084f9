"""From the CPG's oscillator outputs to joint angle references for the four legs (ROS-free).

Hip (Jk1): ``hip_gain * H_k``, the paper's choice (it uses H itself as the hip angle).

Elevation (Jk2, the paper's P*2 signal, which the paper leaves unspecified) and knee (Jk3) follow
the oscillator's phase. The phase of oscillator k is estimated from its output and its rate,
``theta = atan2(-dH/dt / omega, H)``, which for ``H = A cos(omega t)`` is ``omega t``: theta = 0 at
the hip's forward extreme, pi at its rear extreme, and the hip swings forward (dH/dt > 0) for theta
in (pi, 2 pi). The swing (foot in the air) is the window of width ``(1 - duty_factor)`` cycles
centred on the fastest forward hip motion (theta = 3 pi / 2); in it the lift profile is
``s = sin(pi * x)`` for x from 0 to 1 across the window, 0 in stance. Then::

    Jk2 = j2_stance + j2_lift * s        (foot lifted during swing, pressed down in stance)
    Jk3 = j3_stance + j3_lift * s        (knee flexes to clear the surface)
    clawk = claw_open if s > 0 else 0    (claw opens for the swing, closed in stance)

The default duty factor is 0.85: the body rocks as a leg lifts, so the feet the sim sees touching
the ground are down a little less than commanded; at 0.85 the measured duty factor on flat ground
is 0.83-0.87 per leg (at 0.75 commanded it was 0.59-0.75), above the 0.75 that keeps three feet
down in the quarter-period walk.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from kamanbare_description.names import CHANNELS


@dataclass
class LegMappingParams:
    hip_gain: float = 1.0      # rad per unit of H
    duty_factor: float = 0.85  # fraction of a cycle each foot is commanded on the surface
    j2_stance: float = 0.0     # rad
    j2_lift: float = 0.35      # rad added at mid-swing
    j3_stance: float = 0.0     # rad
    j3_lift: float = 0.25      # rad added at mid-swing
    claw_open: float = 0.8     # rad, claw opening during swing

    def validate(self) -> None:
        for k, v in self.__dict__.items():
            if not math.isfinite(v):
                raise ValueError(f'{k} must be finite, got {v}')
        if not 0.5 <= self.duty_factor < 1.0:
            raise ValueError(f'duty_factor must be in [0.5, 1), got {self.duty_factor}')


def oscillator_phase(h: np.ndarray, hdot: np.ndarray, omega: float) -> np.ndarray:
    """Phase in [0, 2 pi) of each oscillator from its output and rate (see module doc)."""
    return np.mod(np.arctan2(-np.asarray(hdot) / omega, np.asarray(h)), 2.0 * np.pi)


def lift_profile(theta: np.ndarray, duty_factor: float) -> np.ndarray:
    """Swing lift s in [0, 1] for each phase (0 during stance)."""
    width = 2.0 * np.pi * (1.0 - duty_factor)
    x = (np.asarray(theta) - (1.5 * np.pi - 0.5 * width)) / width
    return np.where((x > 0.0) & (x < 1.0), np.sin(np.pi * np.clip(x, 0.0, 1.0)), 0.0)


def joint_references(h, hdot, omega: float, p: LegMappingParams, hip_gain=None):
    """Return (names, positions, lift) for the 16 channels in ``kamanbare_description.names.CHANNELS`` order.

    ``hip_gain`` (one per leg) overrides ``p.hip_gain``, for steering and walking backwards.
    """
    h = np.asarray(h, dtype=float)
    s = lift_profile(oscillator_phase(h, hdot, omega), p.duty_factor)
    pos = np.empty(16)
    pos[0::4] = (p.hip_gain if hip_gain is None else np.asarray(hip_gain, float)) * h
    pos[1::4] = p.j2_stance + p.j2_lift * s
    pos[2::4] = p.j3_stance + p.j3_lift * s
    pos[3::4] = np.where(s > 0.0, p.claw_open, 0.0)
    return CHANNELS, pos, s


def stance_references(p: LegMappingParams):
    """Standing still: hips centred, every leg in its stance posture, every claw closed."""
    pos = np.zeros(16)
    pos[1::4] = p.j2_stance
    pos[2::4] = p.j3_stance
    return CHANNELS, pos
