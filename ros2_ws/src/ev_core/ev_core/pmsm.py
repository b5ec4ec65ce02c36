"""PMSM loss model (MODEL.md section 3): copper, iron (R_i(w_e) in parallel with the magnetising
branch, Morimoto model), friction. Amplitude-invariant dq frame, i_od = 0 (surface PM)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import PmsmParams


@dataclass
class PmsmOperatingPoint:
    """Per-point currents, voltages and losses (arrays broadcast over operating points)."""
    torque_e_nm: np.ndarray
    i_d_a: np.ndarray
    i_q_a: np.ndarray
    i_pk_a: np.ndarray
    v_pk_v: np.ndarray
    copper_w: np.ndarray
    iron_w: np.ndarray
    friction_w: np.ndarray


def torque_constant_a_per_nm(p: PmsmParams) -> float:
    """i_oq per N m of electromagnetic torque: 1 / (1.5 n_p Psi_f)."""
    return 1.0 / (1.5 * p.pole_pairs * p.psi_f_wb)


def is_scalar(*xs) -> bool:
    """All Python floats: the control loop's case, computed with math instead of numpy (the
    same formulas; numpy's per-call overhead is several microseconds per operation)."""
    for x in xs:
        if type(x) is not float:
            return False
    return True


def iron_resistance_ohm(p: PmsmParams, w_e):
    return p.ri0_ohm + p.ri_slope_ohm_s_per_rad * (w_e if is_scalar(w_e) else np.asarray(w_e, dtype=float))


def operating_point(p: PmsmParams, torque_nm, speed_radps) -> PmsmOperatingPoint:
    """Currents and losses for output torque ``torque_nm`` at rotor speed ``speed_radps``.

    The electromagnetic torque is T_e = T + T_f sign(w) (friction opposes motion). At
    standstill nothing flows (the model's s(V) = 0 case) unless a torque is asked.
    """
    scalar = is_scalar(torque_nm, speed_radps)
    if scalar:
        t, w, sqrt = torque_nm, speed_radps, math.sqrt
        sign = float((w > 0.0) - (w < 0.0))
    else:
        t = np.asarray(torque_nm, dtype=float)
        w = np.asarray(speed_radps, dtype=float)
        sqrt, sign = np.sqrt, np.sign(w)
    w_e = p.pole_pairs * w
    r_i = iron_resistance_ohm(p, abs(w_e))
    t_e = t + p.friction_torque_nm * sign
    i_oq = t_e * torque_constant_a_per_nm(p)
    i_cd = -w_e * p.lq_h * i_oq / r_i
    i_cq = w_e * p.psi_f_wb / r_i
    i_d = i_cd
    i_q = i_oq + i_cq
    copper = 1.5 * p.ra_ohm * (i_d * i_d + i_q * i_q)
    iron = 1.5 * r_i * (i_cd * i_cd + i_cq * i_cq)
    friction = p.friction_torque_nm * abs(w)
    v_d = p.ra_ohm * i_d - w_e * p.lq_h * i_oq
    v_q = p.ra_ohm * i_q + w_e * p.psi_f_wb
    return PmsmOperatingPoint(t_e, i_d, i_q, sqrt(i_d * i_d + i_q * i_q),
                              sqrt(v_d * v_d + v_q * v_q), copper, iron, friction)


def torque_limit_nm(p: PmsmParams, speed_radps):
    """Largest output torque magnitude at this speed: min(T_max, P_max / |w|)."""
    if is_scalar(speed_radps):
        w = abs(speed_radps)
        return min(p.max_torque_nm, p.max_power_w / w) if w > 0.0 else p.max_torque_nm
    w = np.abs(np.asarray(speed_radps, dtype=float))
    with np.errstate(divide='ignore'):
        return np.minimum(p.max_torque_nm, np.where(w > 0.0, p.max_power_w / np.where(w > 0, w, 1.0), np.inf))
