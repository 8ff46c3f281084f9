"""Environmental field for the sensor stand-ins (ROS-free): temperature, humidity, illuminance.

A forest-canopy field that varies with the height h [m] above the ground and with the time of
day (hour = start_hour + t/3600). A documented model, not measured data:

    day   = sin(2 pi (hour - 9) / 24)                 -1..1, warmest at 15 h
    sun   = max(0, sin(pi (hour - 6) / 12))            0 at night, 1 at noon
    k     = clip(h / canopy_height, 0, 1)
    temperature [deg C]  = t_mean + t_amp * day + t_gradient * h * sun      (sunlit crown warmer)
    humidity [0..1]      = clip(rh_mean - rh_amp * day - rh_gradient * h * sun, 0.05, 1)
    illuminance [lux]    = e_night + e_sun * sun * exp(-extinction * (1 - k))  (Beer-Lambert canopy)

Each reading adds Gaussian noise (temperature_noise deg C, humidity_noise, illuminance_noise as a
fraction of the reading).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class EnvParams:
    start_hour: float = 10.0
    canopy_height: float = 15.0
    t_mean: float = 24.0
    t_amp: float = 4.0
    t_gradient: float = 0.15       # deg C per m in sunlight
    rh_mean: float = 0.80
    rh_amp: float = 0.10
    rh_gradient: float = 0.01      # per m in sunlight
    e_sun: float = 80000.0         # lux above the canopy at noon
    e_night: float = 0.5
    extinction: float = 3.5        # ground light = exp(-3.5) = 3 % of the crown's
    temperature_noise: float = 0.1
    humidity_noise: float = 0.005
    illuminance_noise: float = 0.02


class EnvField:
    def __init__(self, params: EnvParams = EnvParams(), rng: np.random.Generator | None = None):
        self.p = params
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def _factors(self, t: float):
        hour = self.p.start_hour + t / 3600.0
        day = math.sin(2 * math.pi * (hour - 9.0) / 24.0)
        sun = max(0.0, math.sin(math.pi * ((hour % 24.0) - 6.0) / 12.0))
        return day, sun

    def temperature(self, h: float, t: float) -> float:
        day, sun = self._factors(t)
        return self.p.t_mean + self.p.t_amp * day + self.p.t_gradient * max(h, 0.0) * sun

    def humidity(self, h: float, t: float) -> float:
        day, sun = self._factors(t)
        return min(max(self.p.rh_mean - self.p.rh_amp * day - self.p.rh_gradient * max(h, 0.0) * sun, 0.05), 1.0)

    def illuminance(self, h: float, t: float) -> float:
        _, sun = self._factors(t)
        k = min(max(h / self.p.canopy_height, 0.0), 1.0)
        return self.p.e_night + self.p.e_sun * sun * math.exp(-self.p.extinction * (1.0 - k))

    def sample(self, h: float, t: float) -> tuple[float, float, float]:
        """Noisy (temperature degC, relative humidity 0..1, illuminance lux) at height h, time t."""
        r = self.rng
        temp = self.temperature(h, t) + r.normal(0, self.p.temperature_noise)
        rh = min(max(self.humidity(h, t) + r.normal(0, self.p.humidity_noise), 0.0), 1.0)
        lux = max(self.illuminance(h, t) * (1 + r.normal(0, self.p.illuminance_noise)), 0.0)
        return temp, rh, lux
