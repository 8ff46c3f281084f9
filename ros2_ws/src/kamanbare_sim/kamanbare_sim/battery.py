"""Battery model (ROS-free): a 3-cell LiPo pack, open-circuit voltage against charge, internal resistance.

    V_terminal = n_cells * OCV_cell(soc) - R_int * I        soc' = -I / (3600 * capacity_Ah)

The current I is what the four H-bridges draw (sum over channels of duty * motor current, the PWM
mean) plus a constant idle load for the TS-7250, the boards and the sensors. Negative motor
currents (braking) flow back through the L298's diodes and reduce I; I never goes below zero.
All constants are the project's assumptions (the paper gives no battery data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# LiPo cell: state of charge -> open-circuit voltage [V] (typical discharge curve, piecewise linear)
SOC_TABLE = (0.00, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.00)
OCV_TABLE = (3.00, 3.30, 3.50, 3.65, 3.75, 3.85, 3.97, 4.05, 4.20)


@dataclass(frozen=True)
class BatteryParams:
    cells: int = 3
    capacity_ah: float = 2.2
    internal_resistance: float = 0.12   # pack [ohm]
    idle_current: float = 0.35          # electronics [A]
    low_voltage: float = 10.5           # below this (loaded) the pack is reported low [V]
    empty_voltage: float = 9.6          # below this it is reported dead [V]


class Battery:
    def __init__(self, params: BatteryParams = BatteryParams(), charge: float = 1.0):
        if not 0.0 <= charge <= 1.0:
            raise ValueError(f'battery charge {charge} outside 0..1')
        self.p = params
        self.soc = float(charge)
        self.current = params.idle_current
        self.voltage = self.terminal_voltage(self.current)

    def ocv(self, soc: float | None = None) -> float:
        s = self.soc if soc is None else soc
        return self.p.cells * float(np.interp(s, SOC_TABLE, OCV_TABLE))

    def terminal_voltage(self, current: float) -> float:
        return max(self.ocv() - self.p.internal_resistance * current, 0.0)

    def step(self, motor_current: float, dt: float) -> float:
        """Draw idle + motor current [A] for dt seconds; returns the terminal voltage."""
        i = max(self.p.idle_current + float(motor_current), 0.0)
        self.soc = max(self.soc - i * dt / (3600.0 * self.p.capacity_ah), 0.0)
        self.current = i
        self.voltage = self.terminal_voltage(i)
        return self.voltage

    @property
    def low(self) -> bool:
        return self.voltage < self.p.low_voltage

    @property
    def empty(self) -> bool:
        return self.voltage < self.p.empty_voltage or self.soc <= 0.0
