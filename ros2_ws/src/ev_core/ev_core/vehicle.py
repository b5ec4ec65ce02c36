"""Longitudinal road load and brake blending (MODEL.md sections 1-2). Vectorised over steps."""
from __future__ import annotations

import math

import numpy as np

from .params import VehicleParams


def road_load_force_n(p: VehicleParams, speed_mps, accel_mps2, grade=0.0):
    """Tractive force F = m g f s(V) cos(theta) + 0.5 rho C_D A V^2 + m g sin(theta) + m dV/dt.

    ``grade`` is the road slope as a fraction (rise/run), as in the EPA/FASTSim files;
    theta = arctan(grade). s(V) = 1 when moving. At standstill with no acceleration demand the
    force is zero (the car is held by its brakes; no loss while stopped).
    """
    scalar = type(speed_mps) is float and type(accel_mps2) is float and type(grade) is float
    if scalar:                   # the control loop: plain floats, the same formula with math
        v, a, atan, cos, sin = speed_mps, accel_mps2, math.atan, math.cos, math.sin
    else:
        v = np.asarray(speed_mps, dtype=float)
        a = np.asarray(accel_mps2, dtype=float)
        grade, atan, cos, sin = np.asarray(grade, dtype=float), np.arctan, np.cos, np.sin
    theta = atan(grade)
    moving = v > 0.0
    f = (p.mass_kg * p.gravity_mps2 * p.rolling_coefficient * cos(theta) * moving
         + 0.5 * p.air_density_kg_per_m3 * p.drag_coefficient * p.frontal_area_m2 * v * v
         + p.mass_kg * p.gravity_mps2 * sin(theta) + p.mass_kg * a)
    if scalar:
        return f if (moving or a != 0.0) else 0.0
    return np.where(moving | (a != 0.0), f, 0.0)


def wheel_torque_nm(p: VehicleParams, speed_mps, accel_mps2, grade=0.0):
    """Total wheel torque (sum over the four wheels) that follows the speed trace."""
    return p.wheel_radius_m * road_load_force_n(p, speed_mps, accel_mps2, grade)


def blend_brake(p: VehicleParams, wheel_torque):
    """Motor share of the wheel torque: all of it in traction, ``regen_share`` of it in braking.

    Returns (motor_torque_demand, friction_torque). The friction brake also takes whatever the
    motors' limits cannot (added by the caller once the split knows the limits).
    """
    t = np.asarray(wheel_torque, dtype=float)
    motor = np.where(t >= 0.0, t, p.regen_share * t)
    return motor, t - motor


def accel_from_force(p: VehicleParams, speed_mps, force_n, grade=0.0):
    """Forward dynamics: dV/dt from the total force on the car (used by the plant)."""
    resist = road_load_force_n(p, speed_mps, 0.0, grade)
    return (np.asarray(force_n, dtype=float) - resist) / p.mass_kg
