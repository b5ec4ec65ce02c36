"""PMSM + inverter loss model (MODEL.md sections 3-4): hand-computed components, convexity in
torque over the whole torque/speed envelope, the analytic loss rate, and the torque limits."""
import math

import numpy as np
import pytest

from ev_core import inverter as inv
from ev_core import pmsm
from ev_core.drivetrain import MotorDrive

# MODEL.md tables, typed in again so the hand computations below do not read the code's values.
TABLE3 = {
    'pmsm1': dict(n_p=23, R_a=0.031, R_i0=1.5, R_i_slope=0.006, L=0.076e-3, Psi_f=0.0204,
                  T_f=0.2, T_max=80.0, rpm_max=500.0, P_max=2000.0),
    'pmsm2': dict(n_p=23, R_a=0.02, R_i0=1.5, R_i_slope=0.006, L=0.076e-3, Psi_f=0.025,
                  T_f=0.1, T_max=100.0, rpm_max=500.0, P_max=2500.0),
}
TABLE2 = dict(U_f=1.3, R_ds=5.6e-3, R_ak=0.1e-3, t_d=3e-6, f_s=16e3, k_on=5.48e-5, k_off=1.62e-5)
RATED_RADPS = 500.0 * 2.0 * math.pi / 60.0


@pytest.fixture(params=['pmsm1', 'pmsm2'])
def motor(request):
    return request.getfixturevalue(request.param)


@pytest.fixture
def drive(motor, inverter):
    return MotorDrive(motor, inverter)


def test_shipped_parameters_are_the_model_tables(pmsm1, pmsm2, inverter):
    for p, t in ((pmsm1, TABLE3['pmsm1']), (pmsm2, TABLE3['pmsm2'])):
        got = (p.pole_pairs, p.ra_ohm, p.ri0_ohm, p.ri_slope_ohm_s_per_rad, p.ld_h, p.lq_h, p.psi_f_wb,
               p.friction_torque_nm, p.max_torque_nm, p.max_speed_rpm, p.max_power_w)
        want = (t['n_p'], t['R_a'], t['R_i0'], t['R_i_slope'], t['L'], t['L'], t['Psi_f'],
                t['T_f'], t['T_max'], t['rpm_max'], t['P_max'])
        assert got == pytest.approx(want, rel=1e-15)
    got = (inverter.diode_drop_v, inverter.rds_on_ohm, inverter.diode_resistance_ohm, inverter.dead_time_s,
           inverter.switching_frequency_hz, inverter.k_on_j_per_a, inverter.k_off_j_per_a)
    assert got == pytest.approx(tuple(TABLE2.values()), rel=1e-15)


def hand_losses(t: dict, torque: float, w_m: float) -> dict:
    """MODEL.md sections 3-4 written out step by step for one point (i_od = 0, w_m > 0)."""
    w_e = t['n_p'] * w_m
    r_i = t['R_i0'] + t['R_i_slope'] * w_e
    t_e = torque + t['T_f']
    i_oq = t_e / (1.5 * t['n_p'] * t['Psi_f'])
    i_cd = -w_e * t['L'] * i_oq / r_i
    i_cq = w_e * t['Psi_f'] / r_i
    i_d, i_q = i_cd, i_oq + i_cq
    v_d = t['R_a'] * i_d - w_e * t['L'] * i_oq
    v_q = t['R_a'] * i_q + w_e * t['Psi_f']
    i_pk = math.hypot(i_d, i_q)
    i_rms = i_pk / math.sqrt(2.0)
    i_mean = 2.0 * i_pk / math.pi
    u = TABLE2
    d = 2.0 * u['t_d'] * u['f_s']
    return {
        'copper': 1.5 * t['R_a'] * (i_d ** 2 + i_q ** 2),
        'iron': 1.5 * r_i * (i_cd ** 2 + i_cq ** 2),
        'friction': t['T_f'] * w_m,
        'conduction': 3.0 * u['R_ds'] * i_rms ** 2 * (1.0 - d),
        'dead_time': 3.0 * d * (u['U_f'] * i_mean + u['R_ak'] * i_rms ** 2),
        'switching': 3.0 * u['f_s'] * (u['k_on'] + u['k_off']) * i_mean,
        'i_pk': i_pk,
        'v_pk': math.hypot(v_d, v_q),
    }


# A traction point of PMSM #1 above its corner speed and a regeneration point of PMSM #2 where
# the q-current is negative (T_e < 0).
@pytest.mark.parametrize('name, torque, w_m', [('pmsm1', 30.0, 40.0), ('pmsm2', -25.0, 20.0)])
def test_each_component_matches_the_hand_computation(request, inverter, name, torque, w_m):
    drive = MotorDrive(request.getfixturevalue(name), inverter)
    want = hand_losses(TABLE3[name], torque, w_m)
    b = drive.breakdown(torque, w_m)
    got = {'copper': b.copper_w, 'iron': b.iron_w, 'friction': b.friction_w,
           'conduction': b.conduction_w, 'dead_time': b.dead_time_w, 'switching': b.switching_w,
           'i_pk': b.i_pk_a, 'v_pk': b.v_pk_v}
    for key in want:
        assert float(got[key]) == pytest.approx(want[key], rel=1e-12), key
    hand_total = sum(want[k] for k in ('copper', 'iron', 'friction', 'conduction', 'dead_time', 'switching'))
    assert float(b.total_w) == pytest.approx(hand_total, rel=1e-12)
    assert float(drive.loss_w(torque, w_m)) == pytest.approx(hand_total, rel=1e-12)
    # the pieces the module-level functions expose agree too
    assert float(pmsm.operating_point(drive.motor, torque, w_m).copper_w) == pytest.approx(want['copper'], rel=1e-12)
    assert float(inv.loss(inverter, want['i_pk']).switching_w) == pytest.approx(want['switching'], rel=1e-12)


# Grid step of the convexity check. The loss is at most ~1.3 kW, so each value carries an
# absolute round-off of a few ulps, ~1e-12 W, and a second difference L(T-h) - 2 L(T) + L(T+h)
# at most ~5e-12 W (plus ~1e-13 W from rounding of the grid points themselves). The model's
# curvature is at least 2 k^2 (1.5 R_a + alpha_inverter) ~ 0.2 W/(N m)^2, so at h = 0.01 N m a
# true second difference is >= ~2e-5 W: six orders of magnitude above round-off, which can then
# neither fake convexity nor hide a concave stretch. (At h = 1e-5 N m the two would be equal.)
H_NM = 0.01


def curvature_floor(t: dict) -> float:
    """Lower bound of d2L/dT2 from MODEL.md: I_pk^2 is a quadratic in i_oq with curvature >= 2,
    so L'' >= 2 k^2 (1.5 R_a + 1.5 R_ds (1 - D) + 1.5 D R_ak); the iron and diode-drop/switching
    (norm) terms only add curvature."""
    k = 1.0 / (1.5 * t['n_p'] * t['Psi_f'])
    d = 2.0 * TABLE2['t_d'] * TABLE2['f_s']
    return 2.0 * k * k * 1.5 * (t['R_a'] + TABLE2['R_ds'] * (1.0 - d) + d * TABLE2['R_ak'])


def test_total_loss_is_convex_in_torque_over_the_whole_envelope(drive):
    t = TABLE3[drive.motor.name]
    floor = curvature_floor(t)
    speeds = np.concatenate([[0.0, 1e-3, 0.05], np.linspace(0.0, RATED_RADPS, 106)[1:]])
    checked = 0
    for w in speeds:
        lim = min(t['T_max'], t['P_max'] / w) if w > 0 else t['T_max']
        n = math.ceil(2.0 * lim / H_NM)
        torque = np.linspace(-lim, lim, n + 1)          # traction and regeneration, to the limits
        h = 2.0 * lim / n
        loss = drive.breakdown(torque, w).total_w
        d2 = loss[2:] - 2.0 * loss[1:-1] + loss[:-2]
        assert d2.min() > 0.0, f'not convex at w = {w} rad/s'
        assert d2.min() >= floor * h * h * (1.0 - 1e-6), f'curvature below the model floor at w = {w}'
        # the closed form the ELRS solver differentiates is the same function
        np.testing.assert_allclose(drive.loss_w(torque, w), loss, rtol=1e-12)
        checked += torque.size
    assert checked > 1_000_000


def test_loss_rate_matches_central_differences(drive):
    h = 1e-3
    for w in (0.5, 5.0, 20.0, 25.0, 40.0, RATED_RADPS):
        lim = float(drive.torque_limit_nm(w))
        torque = np.linspace(-lim + h, lim - h, 81)
        # stay 1 N m clear of the bend (q-current crossing zero), where L''' is large and the
        # finite difference, not the analytic rate, would be inaccurate
        torque = torque[np.abs(torque - drive.bend_torque_nm(w)) > 1.0]
        rate, curv = drive.loss_rate(torque, w)
        loss = lambda x: drive.breakdown(x, w).total_w  # noqa: E731
        fd_rate = (loss(torque + h) - loss(torque - h)) / (2.0 * h)
        np.testing.assert_allclose(rate, fd_rate, rtol=1e-7, atol=1e-7)
        fd_curv = (drive.loss_rate(torque + h, w)[0] - drive.loss_rate(torque - h, w)[0]) / (2.0 * h)
        np.testing.assert_allclose(curv, fd_curv, rtol=1e-6)
        # the scalar version used by the control loop gives the same numbers
        consts = drive.scalar_consts(w)
        scalar = np.array([drive.scalar_rate(consts, float(x)) for x in torque])
        np.testing.assert_allclose(scalar[:, 0], rate, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(scalar[:, 1], curv, rtol=1e-12)


def test_loss_rate_rises_through_the_bend(drive):
    """Across the q-current zero crossing the rate keeps rising (no kink the solver could miss)."""
    for w in (2.0, 20.0, RATED_RADPS):
        bend = float(drive.bend_torque_nm(w))
        torque = np.linspace(bend - 0.5, bend + 0.5, 20001)
        rate, curv = drive.loss_rate(torque, w)
        assert np.all(np.diff(rate) > 0.0)
        assert np.all(curv > 0.0)


@pytest.mark.parametrize('name', ['pmsm1', 'pmsm2'])
def test_torque_limits(request, inverter, name):
    t = TABLE3[name]
    drive = MotorDrive(request.getfixturevalue(name), inverter)
    corner = t['P_max'] / t['T_max']                        # 25 rad/s for both motors
    speeds = np.array([0.0, 1.0, corner, 1.5 * corner, RATED_RADPS])
    want = np.array([t['T_max'], t['T_max'], t['T_max'], t['P_max'] / (1.5 * corner), t['P_max'] / RATED_RADPS])
    np.testing.assert_allclose(drive.torque_limit_nm(speeds), want, rtol=1e-15)
    np.testing.assert_allclose(drive.torque_limit_nm(-speeds), want, rtol=1e-15)
    assert drive.motor.max_speed_radps == pytest.approx(RATED_RADPS, rel=1e-15)
    # output power at the limit never exceeds P_max anywhere up to the rating
    w = np.linspace(0.0, RATED_RADPS, 1001)
    assert np.all(drive.torque_limit_nm(w) * w <= t['P_max'] * (1 + 1e-15))


def test_float_inputs_take_the_math_path_with_the_same_numbers(drive, vehicle, battery):
    """The control loop passes Python floats and gets math-module results; they equal the numpy
    results elementwise (same formulas) over the envelope, regeneration and standstill included."""
    from ev_core import battery as bat
    from ev_core import vehicle as veh
    rng = np.random.default_rng(7)
    t = rng.uniform(-1.2, 1.2, 400) * drive.motor.max_torque_nm
    w = np.concatenate([rng.uniform(-60.0, 60.0, 396), [0.0, 0.0, 1e-9, -1e-9]])
    vec = drive.breakdown(t, w)
    lim = drive.torque_limit_nm(w)
    for i in range(len(t)):
        b = drive.breakdown(float(t[i]), float(w[i]))
        assert type(b.copper_w) is float and type(b.switching_w) is float
        for f in ('copper_w', 'iron_w', 'friction_w', 'conduction_w', 'dead_time_w', 'switching_w', 'i_pk_a', 'v_pk_v'):
            assert getattr(b, f) == pytest.approx(float(getattr(vec, f)[i]), rel=1e-13, abs=1e-300), (f, t[i], w[i])
        assert drive.torque_limit_nm(float(w[i])) == pytest.approx(float(lim[i]), rel=1e-15)
    v = rng.uniform(0.0, 30.0, 200)
    v[:20] = 0.0
    a = rng.uniform(-3.0, 3.0, 200)
    a[:10] = 0.0
    g = rng.uniform(-0.1, 0.1, 200)
    f_vec = veh.road_load_force_n(vehicle, v, a, g)
    p = rng.uniform(-8e3, 8e3, 200)
    i_vec = bat.current_a(battery, p)
    for k in range(200):
        assert veh.road_load_force_n(vehicle, float(v[k]), float(a[k]), float(g[k])) == pytest.approx(float(f_vec[k]), rel=1e-13, abs=1e-12)
        assert bat.current_a(battery, float(p[k])) == pytest.approx(float(i_vec[k]), rel=1e-14, abs=1e-300)
    with pytest.raises(bat.BatteryOverloadError):
        bat.current_a(battery, 1e9)


def test_reported_efficiency_is_a_ratio_in_0_1_including_weak_regeneration(motor, inverter):
    """motors/<w>/state efficiency: shaft/DC while motoring, DC/shaft while generating, and 0 where
    braking recovers less than the losses (the drive then draws from the battery on both sides).
    A light regenerative torque at speed is that case: -1 N m at 28.6 rad/s (a CI run showed
    -105.8 % there before)."""
    from ev_core.closed_loop import MotorSim
    sim = MotorSim(motor, inverter, time_constant_s=0.0)
    w_max = motor.max_speed_radps
    seen = {'motoring': 0, 'generating': 0, 'nothing recovered': 0}
    for t in np.linspace(-motor.max_torque_nm, motor.max_torque_nm, 81):
        for w in np.linspace(0.0, w_max, 41):
            sim.respond(float(t), float(w), 0.1)
            st = sim.losses(float(w), float(w), 0.1)
            out, dc, eff = st['output_w'], st['dc_power_w'], st['efficiency']
            assert 0.0 <= eff <= 1.0, (t, w, st)
            if out > 0:
                assert eff == pytest.approx(out / dc, rel=1e-15)
                seen['motoring'] += 1
            elif out < 0 and dc < 0:
                assert eff == pytest.approx(dc / out, rel=1e-15)
                seen['generating'] += 1
            else:
                assert eff == 0.0
                seen['nothing recovered'] += out < 0
    assert min(seen.values()) > 0, seen
    sim.respond(-1.0, 28.59, 0.1)
    st = sim.losses(28.59, 28.59, 0.1)
    assert st['output_w'] < 0 < st['dc_power_w'] and st['efficiency'] == 0.0
