"""Closed-form results for a single two-neuron Matsuoka oscillator (Matsuoka 1985, 2011).

For two neurons with mutual inhibition ``a`` (no coupling to others, no feed), the oscillator
has a stable limit cycle when ``1 + Tr/Ta < a < 1 + b`` and its angular frequency is close to::

    omega = (1/Ta) * sqrt(((Tr + Ta) * b - Tr * a) / (Tr * a))

Scaling Tr and Ta together by k scales the period by k. These are approximations for one
oscillator: the paper's network adds the inter-leg inhibition c, which shifts the real period
(see ``analysis.analyse`` for the measured one).
"""

from __future__ import annotations

import math


def oscillation_condition(tr: float, ta: float, b: float, a: float) -> tuple[bool, str]:
    """Return (ok, reason) for Matsuoka's condition ``1 + Tr/Ta < a < 1 + b``."""
    lower = 1.0 + tr / ta
    upper = 1.0 + b
    if a <= lower:
        return False, (f'a = {a:g} <= 1 + Tr/Ta = {lower:g}: the mutual inhibition is too weak for '
                       'a lone oscillator to oscillate (it settles to a fixed point)')
    if a >= upper:
        return False, (f'a = {a:g} >= 1 + b = {upper:g}: the mutual inhibition is too strong for the '
                       'adaptation to release the suppressed neuron (one neuron stays on)')
    return True, f'1 + Tr/Ta = {lower:g} < a = {a:g} < 1 + b = {upper:g}'


def angular_frequency(tr: float, ta: float, b: float, a: float) -> float:
    """Matsuoka's (2011) approximation of the angular frequency [rad/s]; NaN where undefined."""
    arg = ((tr + ta) * b - tr * a) / (tr * a)
    if arg <= 0.0:
        return float('nan')
    return math.sqrt(arg) / ta


def period(tr: float, ta: float, b: float, a: float) -> float:
    """Approximate oscillation period [s] (2 pi / omega)."""
    w = angular_frequency(tr, ta, b, a)
    return 2.0 * math.pi / w if w > 0.0 else float('nan')


def time_constants_for_period(target_period: float, ratio: float, b: float, a: float):
    """Pick (Tr, Ta) with Ta / Tr = ``ratio`` so that the approximate period is ``target_period``.

    With Tr = Ta / r the formula becomes ``omega * Ta = sqrt(((1 + r) * b - a) / a)``.
    """
    if not target_period > 0.0:
        raise ValueError(f'target period must be > 0 s, got {target_period}')
    if not ratio > 0.0:
        raise ValueError(f'Ta/Tr ratio must be > 0, got {ratio}')
    arg = ((1.0 + ratio) * b - a) / a
    if arg <= 0.0:
        raise ValueError(f'no period exists for b = {b}, a = {a}, Ta/Tr = {ratio}: '
                         '(1 + Ta/Tr) * b must exceed a')
    ta = math.sqrt(arg) * target_period / (2.0 * math.pi)
    return ta / ratio, ta


def scale_for_period(tr: float, ta: float, measured_period: float, target_period: float):
    """Scale (Tr, Ta) at a fixed ratio so a network measured at ``measured_period`` runs at the target.

    Exact for the Matsuoka equations (time scales linearly with Tr and Ta together), so it applies
    to the coupled network too, unlike the single-oscillator formula.
    """
    if not (measured_period > 0.0 and target_period > 0.0):
        raise ValueError('periods must be > 0 s')
    k = target_period / measured_period
    return tr * k, ta * k
