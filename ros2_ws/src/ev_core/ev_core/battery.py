"""Battery: Thevenin source U_oc with ohmic resistance R_b (MODEL.md section 5)."""
from __future__ import annotations

import math

import numpy as np

from .params import BatteryParams


class BatteryOverloadError(ValueError):
    """DC power beyond what the battery can deliver (P > U_oc^2 / (4 R_b))."""


def current_a(p: BatteryParams, dc_power_w):
    """Battery current from U_oc I - R_b I^2 = P_dc (the physical, smaller root).

    Written as 2 P / (U + sqrt(U^2 - 4 R P)) so it has no cancellation near P = 0.
    """
    u, r = p.open_circuit_voltage_v, p.internal_resistance_ohm
    if type(dc_power_w) is float:                       # the control loop: plain floats
        disc = u * u - 4.0 * r * dc_power_w
        if disc >= 0.0:
            return 2.0 * dc_power_w / (u + math.sqrt(disc))
    pw = np.asarray(dc_power_w, dtype=float)
    disc = u * u - 4.0 * r * pw
    if np.any(disc < 0.0):
        raise BatteryOverloadError(
            f'DC power {float(np.max(pw)):.1f} W exceeds the battery maximum {u * u / (4 * r):.1f} W')
    return 2.0 * pw / (u + np.sqrt(disc))


def loss_w(p: BatteryParams, current):
    i = current if type(current) is float else np.asarray(current, dtype=float)
    return p.internal_resistance_ohm * i * i


def chemical_power_w(p: BatteryParams, current):
    return p.open_circuit_voltage_v * (current if type(current) is float else np.asarray(current, dtype=float))


def terminal_voltage_v(p: BatteryParams, current):
    return p.open_circuit_voltage_v - p.internal_resistance_ohm * (current if type(current) is float else np.asarray(current, dtype=float))


def soc_after(p: BatteryParams, soc, charge_c):
    """SOC after drawing ``charge_c`` coulombs."""
    return soc - (charge_c if type(charge_c) is float else np.asarray(charge_c, dtype=float)) / (p.capacity_ah * 3600.0)
