"""MOSFET three-phase two-level inverter loss (MODEL.md section 4): channel conduction, body
diode during dead time, switching. Same magnitudes in traction and regeneration."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import InverterParams


@dataclass
class InverterLoss:
    conduction_w: np.ndarray
    dead_time_w: np.ndarray
    switching_w: np.ndarray


def dead_time_share(p: InverterParams) -> float:
    """D = 2 t_d f_s: share of each switching period spent in dead time."""
    return 2.0 * p.dead_time_s * p.switching_frequency_hz


def coefficients(p: InverterParams) -> tuple[float, float]:
    """(alpha, gamma) with P_inv = alpha I_pk^2 + gamma I_pk (I_pk: peak phase current)."""
    d = dead_time_share(p)
    alpha = 1.5 * p.rds_on_ohm * (1.0 - d) + 1.5 * d * p.diode_resistance_ohm
    gamma = (6.0 / math.pi) * (d * p.diode_drop_v + p.switching_frequency_hz * (p.k_on_j_per_a + p.k_off_j_per_a))
    return alpha, gamma


def loss(p: InverterParams, i_pk_a) -> InverterLoss:
    i = i_pk_a if type(i_pk_a) is float else np.asarray(i_pk_a, dtype=float)
    d = dead_time_share(p)
    i_rms_sq = 0.5 * i * i
    mean_rect = 2.0 * i / math.pi
    return InverterLoss(
        conduction_w=3.0 * p.rds_on_ohm * i_rms_sq * (1.0 - d),
        dead_time_w=3.0 * d * (p.diode_drop_v * mean_rect + p.diode_resistance_ohm * i_rms_sq),
        switching_w=3.0 * p.switching_frequency_hz * (p.k_on_j_per_a + p.k_off_j_per_a) * mean_rect,
    )
