"""One wheel drive = PMSM + its inverter: total loss as a function of output torque, its first
and second derivatives (for the ELRS split), the torque limits, and the loss breakdown.

With i_od = 0, x = i_oq = k (T + T_f), a = w_e L_q / R_i, c = w_e Psi_f / R_i:
    i_d = -a x,  i_q = x + c,  I_pk^2 = p2 u^2 + delta  with p2 = 1 + a^2, u = x + c / p2,
    delta = a^2 c^2 / p2.
    L(x) = A I_pk^2 + 1.5 R_i (a^2 x^2 + c^2) + gamma I_pk + T_f |w|
with A = 1.5 R_a + alpha_inverter. L is convex in x: a convex quadratic plus gamma times the
Euclidean norm of an affine map. Near u = 0 (q-current crossing zero in light regeneration) the
norm term has a sharp but smooth bend of width ~ a c; the split solver brackets it explicitly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import inverter as inv
from . import pmsm
from .params import InverterParams, PmsmParams

WHEELS = ('fl', 'fr', 'rl', 'rr')
_I_FLOOR = 1e-100


@dataclass(frozen=True)
class LossBreakdown:
    """Per-point loss components in W, plus electrical quantities."""
    copper_w: np.ndarray
    iron_w: np.ndarray
    friction_w: np.ndarray
    conduction_w: np.ndarray
    dead_time_w: np.ndarray
    switching_w: np.ndarray
    i_pk_a: np.ndarray
    v_pk_v: np.ndarray

    @property
    def pmsm_w(self):
        return self.copper_w + self.iron_w + self.friction_w

    @property
    def inverter_w(self):
        return self.conduction_w + self.dead_time_w + self.switching_w

    @property
    def total_w(self):
        return self.pmsm_w + self.inverter_w


@dataclass(frozen=True)
class MotorDrive:
    motor: PmsmParams
    inverter: InverterParams = field(default_factory=InverterParams)

    # --- constants -------------------------------------------------------------------------
    @property
    def k(self) -> float:
        return pmsm.torque_constant_a_per_nm(self.motor)

    def _consts(self):
        a_inv, gamma = inv.coefficients(self.inverter)
        return 1.5 * self.motor.ra_ohm + a_inv, gamma

    def coefficients(self, speed_radps):
        """Speed-dependent coefficients (arrays): k, a^2, c, p2, delta, Q2, A, gamma, R_i."""
        m = self.motor
        w = np.abs(np.asarray(speed_radps, dtype=float))
        w_e = m.pole_pairs * w
        r_i = m.ri0_ohm + m.ri_slope_ohm_s_per_rad * w_e
        a = w_e * m.lq_h / r_i
        c = w_e * m.psi_f_wb / r_i
        a2 = a * a
        p2 = 1.0 + a2
        delta = a2 * c * c / p2
        big_a, gamma = self._consts()
        q2 = big_a * p2 + 1.5 * r_i * a2
        return self.k, a2, c, p2, delta, q2, big_a, gamma, r_i

    # --- loss and derivatives in output torque --------------------------------------------
    def loss_w(self, torque_nm, speed_radps):
        """Total PMSM + inverter loss (W) at output torque T and rotor speed w."""
        k, a2, c, p2, delta, q2, big_a, gamma, r_i = self.coefficients(speed_radps)
        w = np.abs(np.asarray(speed_radps, dtype=float))
        x = k * (np.asarray(torque_nm, dtype=float) + self.motor.friction_torque_nm * (w > 0))
        u = x + c / p2
        i_pk = np.sqrt(p2 * u * u + delta)
        return (big_a * i_pk * i_pk + 1.5 * r_i * (a2 * x * x + c * c) + gamma * i_pk
                + self.motor.friction_torque_nm * w)

    def loss_rate(self, torque_nm, speed_radps):
        """(dL/dT in W per N m, d2L/dT2) at output torque T."""
        k, a2, c, p2, delta, q2, big_a, gamma, r_i = self.coefficients(speed_radps)
        w = np.abs(np.asarray(speed_radps, dtype=float))
        x = k * (np.asarray(torque_nm, dtype=float) + self.motor.friction_torque_nm * (w > 0))
        u = x + c / p2
        i_pk = np.maximum(np.sqrt(p2 * u * u + delta), _I_FLOOR)
        d1 = 2.0 * q2 * x + 2.0 * big_a * c + gamma * p2 * u / i_pk
        d2 = 2.0 * q2 + gamma * p2 * delta / (i_pk * i_pk * i_pk)
        return k * d1, k * k * d2

    def bend_torque_nm(self, speed_radps):
        """Output torque where the q-current crosses zero (the bend of the inverter term)."""
        k, a2, c, p2, *_ = self.coefficients(speed_radps)
        w = np.abs(np.asarray(speed_radps, dtype=float))
        return -(c / p2) / k - self.motor.friction_torque_nm * (w > 0)

    def torque_limit_nm(self, speed_radps):
        return pmsm.torque_limit_nm(self.motor, speed_radps)

    def breakdown(self, torque_nm, speed_radps) -> LossBreakdown:
        """All loss components (W) at output torque T and speed w."""
        op = pmsm.operating_point(self.motor, torque_nm, speed_radps)
        il = inv.loss(self.inverter, op.i_pk_a)
        return LossBreakdown(op.copper_w, op.iron_w, op.friction_w, il.conduction_w,
                             il.dead_time_w, il.switching_w, op.i_pk_a, op.v_pk_v)

    # --- a failed (unpowered) drive ---------------------------------------------------------
    def open_circuit_loss_w(self, speed_radps: float) -> tuple[float, float]:
        """(iron W, friction W) of the drive spinning with its inverter off: no stator current,
        the magnets' back-EMF e = w_e Psi_f drives the iron-loss branch, 1.5 e^2 / R_i(w_e)
        (the small w_e L i_o term neglected), plus the bearing friction T_f |w|."""
        m = self.motor
        w = abs(float(speed_radps))
        w_e = m.pole_pairs * w
        e = w_e * m.psi_f_wb
        return 1.5 * e * e / (m.ri0_ohm + m.ri_slope_ohm_s_per_rad * w_e), m.friction_torque_nm * w

    def open_circuit_drag_nm(self, speed_radps: float) -> float:
        """Output torque of the unpowered drive: its open-circuit loss as a drag (<= 0 forward)."""
        w = float(speed_radps)
        if w == 0.0:
            return 0.0
        iron, fric = self.open_circuit_loss_w(w)
        return -math.copysign((iron + fric) / abs(w), w)

    # --- scalar versions for the control loop (pure Python, no numpy overhead) ------------
    def scalar_consts(self, speed_radps: float):
        m = self.motor
        w = abs(speed_radps)
        w_e = m.pole_pairs * w
        r_i = m.ri0_ohm + m.ri_slope_ohm_s_per_rad * w_e
        a = w_e * m.lq_h / r_i
        c = w_e * m.psi_f_wb / r_i
        a2 = a * a
        p2 = 1.0 + a2
        big_a, gamma = self._consts()
        tf = m.friction_torque_nm if w > 0 else 0.0
        return (self.k, a2 * c * c / p2, c / p2, p2, big_a * p2 + 1.5 * r_i * a2,
                2.0 * big_a * c, gamma, tf)

    @staticmethod
    def scalar_rate(consts, torque_nm: float):
        k, delta, ck, p2, q2, b1, gamma, tf = consts
        x = k * (torque_nm + tf)
        u = x + ck
        i_pk = max(math.sqrt(p2 * u * u + delta), _I_FLOOR)
        return (k * (2.0 * q2 * x + b1 + gamma * p2 * u / i_pk),
                k * k * (2.0 * q2 + gamma * p2 * delta / (i_pk * i_pk * i_pk)))


def voltage_limit_v(dc_voltage_v: float) -> float:
    """Largest stator voltage amplitude of a sine-PWM two-level inverter: U_dc / sqrt(3)."""
    return dc_voltage_v / math.sqrt(3.0)


@dataclass(frozen=True)
class Drivetrain:
    """Four (or N) wheel drives. ``front[i]`` marks front-axle drives (for beta)."""
    drives: tuple[MotorDrive, ...]
    front: tuple[bool, ...]
    names: tuple[str, ...] = WHEELS

    @classmethod
    def four_wheel(cls, front: PmsmParams, rear: PmsmParams, inverter: InverterParams | None = None):
        inverter = inverter or InverterParams()
        f, r = MotorDrive(front, inverter), MotorDrive(rear, inverter)
        return cls((f, f, r, r), (True, True, False, False))

    @property
    def n(self) -> int:
        return len(self.drives)
