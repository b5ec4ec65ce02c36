"""Torque split strategies for N wheel drives: ASS, fixed beta, ELRS (MODEL.md section 6).

All strategies respect each drive's torque limit min(T_max, P_max / w). What the available drives
cannot deliver is returned as ``unmet_nm`` (the friction brake takes it in braking; in traction it
is a shortfall the caller reports).

ELRS minimises sum_i L_i(T_i) s.t. sum_i T_i = T, |T_i| <= Tlim_i(w). L_i is strictly convex, so
drives with identical parameters get identical torques at the optimum; the drives are grouped by
parameters and the problem is solved over groups:
- one group: equal split (the ASS, exact).
- two groups (the paper's front/rear case, also with one failed drive): a 1-D bracketed Newton on
  the first group's torque of h(t) = L_1'(t) - L_2'(t_2(t)), which rises strictly; the bends of
  both drives are located first so Newton only works on smooth pieces.
- more groups: bisection on the common loss rate lambda with exact per-drive inversion.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .drivetrain import _I_FLOOR, Drivetrain, MotorDrive

RATE_TOL = 1e-9      # W per N m: free drives' loss rates agree to this
_NEWTON_FULL = 3     # iterations on all points before the straggler loop (a converged point
_NEWTON_MAX = 66     # stays put, so this split only moves work, never changes a result)


@dataclass
class SplitResult:
    torque_nm: np.ndarray      # (M, N) per-drive output torque
    unmet_nm: np.ndarray       # (M,) demand the drives could not take
    beta: np.ndarray           # (M,) front share (T_fl + T_fr) / T of the delivered torque (nan at 0)


def parse_strategy(text: str) -> tuple[str, float | None]:
    """'elrs' | 'ass' | 'beta=0.3' | 'fixed' (beta 0.5) -> (name, beta)."""
    t = str(text).strip().lower()
    if t in ('elrs', 'ass'):
        return t, None
    if t == 'fixed':
        return 'fixed', 0.5
    for prefix in ('beta=', 'fixed='):
        if t.startswith(prefix):
            try:
                beta = float(t[len(prefix):])
            except ValueError:
                beta = math.nan
            if not 0.0 <= beta <= 1.0:
                raise ValueError(f"strategy '{text}': beta must be a number in [0, 1]")
            return 'fixed', beta
    raise ValueError(f"unknown strategy '{text}' (expected elrs, ass, or beta=<0..1>)")


def _groups(dt: Drivetrain, available):
    """Group indices of available drives with identical parameters."""
    groups: list[tuple[MotorDrive, list[int]]] = []
    for i, d in enumerate(dt.drives):
        if not available[i]:
            continue
        for g in groups:
            if g[0] == d:
                g[1].append(i)
                break
        else:
            groups.append((d, [i]))
    return groups


def _limits(dt: Drivetrain, w, available):
    lim = np.stack([d.torque_limit_nm(w) if available[i] else np.zeros_like(w)
                    for i, d in enumerate(dt.drives)], axis=-1)
    return lim


def _finish(dt: Drivetrain, torques, demand):
    front = np.asarray(dt.front, dtype=bool)
    delivered = torques.sum(axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        beta = np.where(delivered != 0.0, torques[..., front].sum(axis=-1) / np.where(delivered != 0.0, delivered, 1.0), np.nan)
    return SplitResult(torques, demand - delivered, beta)


# ---------------------------------------------------------------------------------------------
# Fixed-ratio strategies


def split_fixed(dt: Drivetrain, torque_nm, speed_radps, beta: float | None, available=None) -> SplitResult:
    """Fixed front share ``beta`` (None: ASS, equal torque for every available drive).

    Each drive takes its share up to its limit; what an axle cannot take moves to the other
    axle's drives (within their limits), as a VCU does when one axle saturates.
    """
    t = np.atleast_1d(np.asarray(torque_nm, dtype=float))
    w = np.broadcast_to(np.atleast_1d(np.asarray(speed_radps, dtype=float)), t.shape)
    avail = np.ones(dt.n, bool) if available is None else np.asarray(available, bool)
    lim = _limits(dt, w, avail)
    front = np.asarray(dt.front, bool)
    n_f = int((avail & front).sum())
    n_r = int((avail & ~front).sum())
    share = np.zeros(dt.n)
    if beta is None:
        share[avail] = 1.0 / max(int(avail.sum()), 1)
    else:
        b = beta if n_r else 1.0
        b = b if n_f else 0.0
        share[avail & front] = b / max(n_f, 1)
        share[avail & ~front] = (1.0 - b) / max(n_r, 1)
    tq = np.clip(t[:, None] * share, -lim, lim)
    for _ in range(2):   # move the remainder to drives with headroom, equally
        rest = t - tq.sum(axis=1)
        room = np.where(rest[:, None] >= 0, lim - tq, -lim - tq)
        has = (np.abs(room) > 0) & avail
        cnt = has.sum(axis=1)
        extra = np.where(cnt > 0, rest / np.maximum(cnt, 1), 0.0)[:, None] * has
        tq = np.clip(tq + extra, -lim, lim)
    return _finish(dt, tq, t)


# ---------------------------------------------------------------------------------------------
# ELRS, vectorised


class _Rates:
    """``MotorDrive.loss_rate`` and ``bend_torque_nm`` at fixed speeds, with the speed-dependent
    coefficients computed once instead of at every call. The same floating-point operations in the
    same order as ``MotorDrive.loss_rate``, so the results are bitwise the same."""
    __slots__ = ('k', 'kk', 'tf', 'cp', 'p2', 'delta', 'q2x2', 'b1', 'gp', 'gpd')

    @classmethod
    def of(cls, d: MotorDrive, w) -> '_Rates':
        k, a2, c, p2, delta, q2, big_a, gamma, r_i = d.coefficients(w)
        self = cls()
        self.k, self.kk = k, k * k
        self.tf = d.motor.friction_torque_nm * (np.abs(np.asarray(w, dtype=float)) > 0)
        self.cp, self.p2, self.delta = c / p2, p2, delta
        self.q2x2, self.b1 = 2.0 * q2, 2.0 * big_a * c
        self.gp = gamma * p2
        self.gpd = self.gp * delta
        return self

    def take(self, idx) -> '_Rates':
        sub = _Rates()
        sub.k, sub.kk = self.k, self.kk
        for name in ('tf', 'cp', 'p2', 'delta', 'q2x2', 'b1', 'gp', 'gpd'):
            setattr(sub, name, getattr(self, name)[idx])
        return sub

    def __call__(self, torque):
        """(dL/dT, d2L/dT2) at output torque ``torque``."""
        x = self.k * (torque + self.tf)
        u = x + self.cp
        i_pk = np.maximum(np.sqrt(self.p2 * u * u + self.delta), _I_FLOOR)
        return (self.k * (self.q2x2 * x + self.b1 + self.gp * u / i_pk),
                self.kk * (self.q2x2 + self.gpd / (i_pk * i_pk * i_pk)))

    def bend(self):
        return -self.cp / self.k - self.tf


def _two_group_solve(d1: MotorDrive, m1: int, d2: MotorDrive, m2: int, total, w, lim1, lim2):
    """Per-drive torque t1 of group 1 (group 2 gets (total - m1 t1) / m2). ``total`` feasible."""
    rate1, rate2 = _Rates.of(d1, w), _Rates.of(d2, w)
    a = np.maximum(-lim1, (total - m2 * lim2) / m1)
    b = np.minimum(lim1, (total + m2 * lim2) / m1)
    b = np.maximum(a, b)

    def h(t1):
        r1, s1 = rate1(t1)
        r2, s2 = rate2((total - m1 * t1) / m2)
        return r1 - r2, s1 + (m1 / m2) * s2

    ha, _ = h(a)
    hb, _ = h(b)
    # Narrow the bracket at both drives' bends, so Newton runs on a smooth piece.
    for p in (rate1.bend(), (total - m2 * rate2.bend()) / m1):
        p = np.clip(p, a, b)
        hp, _ = h(p)
        left = hp < 0.0
        a = np.where(left, p, a)
        ha = np.where(left, hp, ha)
        b = np.where(left, b, p)
        hb = np.where(left, hb, hp)
    with np.errstate(invalid='ignore', divide='ignore'):
        t = np.where(hb > ha, a - ha * (b - a) / (hb - ha), 0.5 * (a + b))
    t = np.clip(t, a, b)
    t = np.where(ha >= 0.0, a, np.where(hb <= 0.0, b, t))
    done = (ha >= 0.0) | (hb <= 0.0)

    def step(t, a, b, tot, r1f, r2f):
        r1, s1 = r1f(t)
        r2, s2 = r2f((tot - m1 * t) / m2)
        hv = r1 - r2
        hd = s1 + (m1 / m2) * s2
        a = np.where(hv < 0.0, t, a)
        b = np.where(hv > 0.0, t, b)
        tn = t - hv / hd
        bad = ~((tn > a) & (tn < b))
        tn = np.where(bad, 0.5 * (a + b), tn)
        conv = (np.abs(hv) <= RATE_TOL) | (b - a <= 1e-13 * (1.0 + np.abs(t)))
        return np.where(conv, t, tn), a, b, conv

    for _ in range(_NEWTON_FULL):
        t, a, b, conv = step(t, a, b, total, rate1, rate2)
    conv = conv | done
    idx = np.flatnonzero(~conv)
    for _ in range(_NEWTON_MAX - _NEWTON_FULL):
        if idx.size == 0:
            break
        ti, ai, bi, ci = step(t[idx], a[idx], b[idx], total[idx], rate1.take(idx), rate2.take(idx))
        t[idx], a[idx], b[idx] = ti, ai, bi
        idx = idx[~ci]
    return t


def _invert_rate(rate: _Rates, lam, lim):
    """Torque at which a drive has loss rate ``lam`` (clipped to +-lim). Bisection-safe Newton."""
    lo, hi = -lim, lim.copy()
    r_lo, _ = rate(lo)
    r_hi, _ = rate(hi)
    bend = np.clip(rate.bend(), lo, hi)
    r_b, _ = rate(bend)
    lo = np.where(r_b < lam, bend, lo)
    hi = np.where(r_b < lam, hi, bend)
    t = 0.5 * (lo + hi)
    for _ in range(80):
        r, s = rate(t)
        lo = np.where(r < lam, t, lo)
        hi = np.where(r > lam, t, hi)
        tn = t - (r - lam) / s
        t = np.where((tn > lo) & (tn < hi), tn, 0.5 * (lo + hi))
    return np.where(lam <= r_lo, -lim, np.where(lam >= r_hi, lim, t))


def _general_solve(groups, total, w, lims):
    """Common loss rate by bisection; returns per-group per-drive torque list."""
    rf = [_Rates.of(d, w) for d, _ in groups]
    rates = [(f(-l)[0], f(l)[0]) for f, l in zip(rf, lims)]
    lam_lo = np.min(np.stack([r[0] for r in rates]), axis=0)
    lam_hi = np.max(np.stack([r[1] for r in rates]), axis=0)
    for _ in range(100):
        lam = 0.5 * (lam_lo + lam_hi)
        s = sum(len(idx) * _invert_rate(f, lam, l) for (d, idx), f, l in zip(groups, rf, lims))
        lam_lo = np.where(s < total, lam, lam_lo)
        lam_hi = np.where(s >= total, lam, lam_hi)
    ts = [_invert_rate(f, 0.5 * (lam_lo + lam_hi), l) for f, l in zip(rf, lims)]
    # close the sum exactly on the free groups (the bisection leaves ~1e-14 relative)
    resid = total - sum(len(idx) * t for (d, idx), t in zip(groups, ts))
    free = [np.abs(t) < l for t, l in zip(ts, lims)]
    nfree = sum(len(idx) * f for (d, idx), f in zip(groups, free))
    return [np.where(f, t + resid / np.maximum(nfree, 1), t) for t, f in zip(ts, free)]


_CHUNK = 1 << 15   # points per block: keeps the working set in cache (2x faster at 1e6 points)


def split_elrs(dt: Drivetrain, torque_nm, speed_radps, available=None) -> SplitResult:
    """Equal-loss-rate split (exact optimum of the convex allocation), vectorised over points."""
    t = np.atleast_1d(np.asarray(torque_nm, dtype=float))
    w = np.ascontiguousarray(np.broadcast_to(np.atleast_1d(np.asarray(speed_radps, dtype=float)), t.shape))
    if t.size > _CHUNK:
        parts = [split_elrs(dt, t[i:i + _CHUNK], w[i:i + _CHUNK], available) for i in range(0, t.size, _CHUNK)]
        return SplitResult(np.concatenate([p.torque_nm for p in parts]),
                           np.concatenate([p.unmet_nm for p in parts]),
                           np.concatenate([p.beta for p in parts]))
    avail = np.ones(dt.n, bool) if available is None else np.asarray(available, bool)
    groups = _groups(dt, avail)
    tq = np.zeros(t.shape + (dt.n,))
    if not groups:
        return _finish(dt, tq, t)
    lims = [d.torque_limit_nm(w) for d, _ in groups]
    cap = sum(len(idx) * l for (d, idx), l in zip(groups, lims))
    total = np.clip(t, -cap, cap)
    if len(groups) == 1:
        per = [total / len(groups[0][1])]
    elif len(groups) == 2:
        (d1, i1), (d2, i2) = groups
        t1 = _two_group_solve(d1, len(i1), d2, len(i2), total, w, lims[0], lims[1])
        per = [t1, (total - len(i1) * t1) / len(i2)]
    else:
        per = _general_solve(groups, total, w, lims)
    for (d, idx), p, l in zip(groups, per, lims):
        tq[:, idx] = np.clip(p, -l, l)[:, None]
    return _finish(dt, tq, t)


def split(dt: Drivetrain, strategy: str, torque_nm, speed_radps, available=None) -> SplitResult:
    name, beta = parse_strategy(strategy)
    if name == 'elrs':
        return split_elrs(dt, torque_nm, speed_radps, available)
    return split_fixed(dt, torque_nm, speed_radps, None if name == 'ass' else beta, available)


# ---------------------------------------------------------------------------------------------
# Scalar ELRS for the control loop


class ScalarElrs:
    """ELRS for one operating point per call, in plain Python floats (tens of microseconds).

    Same algorithm as the vectorised two-group solve; for one group it is the equal split and
    for more groups it falls back to the vectorised general solver.
    """

    def __init__(self, dt: Drivetrain):
        self.dt = dt
        self._group_cache: dict[tuple[bool, ...], list] = {}

    def __call__(self, torque_nm: float, speed_radps: float, available=None) -> tuple[list[float], float]:
        """Returns (per-drive torques, unmet torque)."""
        avail = (True,) * self.dt.n if available is None else tuple(bool(a) for a in available)
        groups = self._group_cache.get(avail)
        if groups is None:
            groups = self._group_cache[avail] = _groups(self.dt, avail)
        out = [0.0] * self.dt.n
        if not groups:
            return out, torque_nm
        w = abs(speed_radps)
        lims = [d.torque_limit_nm(w) for d, _ in groups]       # plain floats in, plain floats out
        cap = sum(len(idx) * l for (d, idx), l in zip(groups, lims))
        total = min(max(torque_nm, -cap), cap)
        if len(groups) == 1:
            per = [total / len(groups[0][1])]
        elif len(groups) == 2:
            (d1, i1), (d2, i2) = groups
            t1 = self._two(d1, len(i1), d2, len(i2), total, speed_radps, lims[0], lims[1])
            per = [t1, (total - len(i1) * t1) / len(i2)]
        else:
            res = split_elrs(self.dt, [torque_nm], [speed_radps], avail)
            return [float(x) for x in res.torque_nm[0]], float(res.unmet_nm[0])
        for (d, idx), p, l in zip(groups, per, lims):
            p = min(max(p, -l), l)
            for i in idx:
                out[i] = p
        return out, torque_nm - sum(out)

    @staticmethod
    def _two(d1, m1, d2, m2, total, w, l1, l2):
        c1, c2 = d1.scalar_consts(w), d2.scalar_consts(w)
        rate = MotorDrive.scalar_rate
        r = m1 / m2

        def h(t):
            r1, s1 = rate(c1, t)
            r2, s2 = rate(c2, (total - m1 * t) / m2)
            return r1 - r2, s1 + r * s2

        a = max(-l1, (total - m2 * l2) / m1)
        b = max(a, min(l1, (total + m2 * l2) / m1))
        ha, hb = h(a)[0], h(b)[0]
        if ha >= 0.0:
            return a
        if hb <= 0.0:
            return b
        for p in (-c1[2] / c1[0] - c1[7], (total - m2 * (-c2[2] / c2[0] - c2[7])) / m1):
            if a < p < b:
                hp = h(p)[0]
                if hp < 0.0:
                    a, ha = p, hp
                else:
                    b, hb = p, hp
        t = a - ha * (b - a) / (hb - ha) if hb > ha else 0.5 * (a + b)
        for _ in range(80):
            hv, hd = h(t)
            if abs(hv) <= RATE_TOL:
                break
            if hv < 0.0:
                a = t
            else:
                b = t
            if b - a <= 1e-13 * (1.0 + abs(t)):
                break
            tn = t - hv / hd
            t = tn if a < tn < b else 0.5 * (a + b)
        return t
