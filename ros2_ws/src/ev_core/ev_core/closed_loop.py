"""Forward-facing closed loop: the cores of the ROS nodes, in plain Python.

The graph's nodes are thin adapters over these classes, and ``simulate`` runs the same cores in
a plain loop in the same order as the lockstep graph, so the graph and this loop agree to
round-off by construction. One step k covers [t_k, t_k+1]:

1. reference: the speed the car must reach at t_k+1 (and the grade);
2. VCU (``Vcu.step``): PI driver with road-load feedforward -> wheel torque, brake blending,
   split within the motors' limits -> motor torque commands and friction brake;
3. motors (``MotorSim.respond``): first-order torque response -> step-mean delivered torque;
4. plant (``Plant.integrate``): longitudinal dynamics with the step-mean speed (energy-exact
   midpoint rule) -> speed at t_k+1;
5. motors (``MotorSim.losses``): losses by component at the step-mean rotor speed;
6. plant (``Plant.battery_step``): DC power -> battery current, loss, SOC;
7. accountant (``Accountant.add``): energies by component (same keys as the offline engine).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import battery as bat
from . import vehicle as veh
from .cycles import Cycle
from .drivetrain import MotorDrive, voltage_limit_v
from .engine import BETA_MIN_TORQUE_NM, DRIVE_KEYS, ENERGY_KEYS
from .params import BatteryParams, InverterParams, PmsmParams, VehicleParams
from .split import ScalarElrs, parse_strategy, split_fixed

N_WHEELS = 4
# the labelled fields of a motor's state (ev_msgs_py.contract.MOTOR_FIELDS is this tuple)
_DRIVE_W = tuple((k, f'{k}_w') for k in DRIVE_KEYS)      # component -> its MOTOR_STATE_KEYS field
MOTOR_STATE_KEYS = ('torque_command_nm', 'torque_nm', 'speed_radps', 'torque_limit_nm',
                    'pmsm_copper_w', 'pmsm_iron_w', 'pmsm_friction_w',
                    'inverter_conduction_w', 'inverter_dead_time_w', 'inverter_switching_w',
                    'output_w', 'dc_power_w', 'efficiency', 'current_pk_a', 'voltage_pk_v',
                    'voltage_limit_exceeded', 'available')


@dataclass(frozen=True)
class DriverGains:
    kp_nm_per_mps: float = 150.0
    ki_nm_per_m: float = 30.0
    integrator_limit_nm: float = 200.0
    feedforward: bool = True


@dataclass
class VcuOutput:
    motor_nm: list[float]
    brake_nm: list[float]          # friction brake torque per wheel (<= 0 while moving forward)
    wheel_torque_nm: float
    motor_demand_nm: float
    friction_brake_nm: float
    unmet_nm: float
    beta: float
    tracking_error_mps: float
    integrator_nm: float
    feedforward_nm: float
    available: tuple[bool, ...] = (True,) * 4


class Vcu:
    """Driver PI (anti-windup by conditional integration and clamping) + feedforward, brake
    blending and the split, for four drives fl, fr, rl, rr."""

    def __init__(self, vehicle: VehicleParams, front: PmsmParams, rear: PmsmParams,
                 inverter: InverterParams, strategy: str = 'elrs', gains: DriverGains = DriverGains()):
        from .drivetrain import Drivetrain
        self.vehicle = vehicle
        self.gains = gains
        self.dt_train = Drivetrain.four_wheel(front, rear, inverter)
        self.strategy, self.beta = parse_strategy(strategy)
        self._elrs = ScalarElrs(self.dt_train)
        self.integrator = 0.0
        self.available = [True] * N_WHEELS

    def mark_failed(self, index: int) -> None:
        """Take drive ``index`` out of the split (latched); the feedforward then also covers
        its open-circuit drag."""
        self.available[index] = False

    def mark_available(self, index: int) -> None:
        """Take drive ``index`` into the split again (it answers again)."""
        self.available[index] = True

    def failed_drag_nm(self, speed_radps: float) -> float:
        return sum(d.open_circuit_drag_nm(speed_radps)
                   for d, ok in zip(self.dt_train.drives, self.available) if not ok)

    def split(self, demand_nm: float, speed_radps: float) -> tuple[list[float], float]:
        if self.strategy == 'elrs':
            return self._elrs(demand_nm, speed_radps, self.available)
        res = split_fixed(self.dt_train, [demand_nm], [speed_radps],
                          None if self.strategy == 'ass' else self.beta, self.available)
        return [float(x) for x in res.torque_nm[0]], float(res.unmet_nm[0])

    def step(self, ref_next_mps: float, ref_now_mps: float, speed_mps: float, grade: float, dt_s: float) -> VcuOutput:
        p, g = self.vehicle, self.gains
        err = ref_now_mps - speed_mps
        ff = 0.0
        if g.feedforward:
            v_mean = 0.5 * (speed_mps + ref_next_mps)
            ff = float(veh.wheel_torque_nm(p, v_mean, (ref_next_mps - speed_mps) / dt_s, grade))
            if not all(self.available):
                ff -= self.failed_drag_nm(max(speed_mps, 0.0) / p.wheel_radius_m)
        stopped = ref_next_mps <= 0.0 and speed_mps <= 1e-9
        if stopped:
            self.integrator = 0.0
        wheel = ff + g.kp_nm_per_mps * err + self.integrator
        if stopped:
            wheel = 0.0
        motor_demand, friction = (wheel, 0.0) if wheel >= 0.0 else (p.regen_share * wheel, (1 - p.regen_share) * wheel)
        speed_radps = max(speed_mps, 0.0) / p.wheel_radius_m
        motor, unmet = self.split(motor_demand, speed_radps)
        if motor_demand < 0.0:
            friction += unmet      # the friction brake takes what the motors cannot
        # anti-windup: integrate only when the drives are not saturated in the error's direction
        saturated = abs(unmet) > 1e-9 and (unmet > 0) == (err > 0)
        if not stopped and not saturated:
            self.integrator = min(max(self.integrator + g.ki_nm_per_m * err * dt_s,
                                      -g.integrator_limit_nm), g.integrator_limit_nm)
        delivered = sum(motor)
        front = motor[0] + motor[1]
        beta = front / delivered if delivered != 0.0 else math.nan
        brake = [friction / N_WHEELS] * N_WHEELS
        return VcuOutput(motor, brake, wheel, motor_demand, friction,
                         unmet if motor_demand > 0 else 0.0, beta, err, self.integrator, ff, tuple(self.available))


class MotorSim:
    """One wheel drive: first-order torque response within the limits, then losses."""

    def __init__(self, motor: PmsmParams, inverter: InverterParams, time_constant_s: float = 0.01,
                 dc_voltage_v: float = 53.0):
        self.drive = MotorDrive(motor, inverter)
        self.tau = time_constant_s
        self.torque_end = 0.0           # torque at the end of the last step
        self.torque_mean = 0.0          # step-mean torque of the current step
        self.command = 0.0
        self.angle_rad = 0.0
        self.voltage_limit_v = voltage_limit_v(dc_voltage_v)

    def respond(self, command_nm: float, speed_radps: float, dt_s: float) -> float:
        """Step-mean delivered torque for a command held over the step."""
        lim = float(self.drive.torque_limit_nm(speed_radps)) if speed_radps > 0 else self.drive.motor.max_torque_nm
        cmd = min(max(command_nm, -lim), lim)
        self.command = cmd
        if self.tau > 0.0:
            decay = math.exp(-dt_s / self.tau)
            mean = cmd + (self.torque_end - cmd) * (self.tau / dt_s) * (1.0 - decay)
            end = cmd + (self.torque_end - cmd) * decay
        else:
            mean = end = cmd
        self.torque_mean, self.torque_end = mean, end
        return mean

    def losses(self, speed_start_radps: float, speed_end_radps: float, dt_s: float) -> dict[str, float]:
        """Losses over the step at its mean rotor speed; advances the rotor angle."""
        w = 0.5 * (speed_start_radps + speed_end_radps)
        self.angle_rad = (self.angle_rad + w * dt_s) % (2.0 * math.pi)
        t = self.torque_mean
        if w == 0.0:
            comp = dict.fromkeys(DRIVE_KEYS, 0.0)
            i_pk = v_pk = 0.0
        else:
            b = self.drive.breakdown(t, w)
            comp = {'pmsm_copper': float(b.copper_w), 'pmsm_iron': float(b.iron_w),
                    'pmsm_friction': float(b.friction_w), 'inverter_conduction': float(b.conduction_w),
                    'inverter_dead_time': float(b.dead_time_w), 'inverter_switching': float(b.switching_w)}
            i_pk, v_pk = float(b.i_pk_a), float(b.v_pk_v)
        out = t * w
        loss = sum(comp.values())
        dc = out + loss
        # motoring: shaft out / DC in; generating: DC out / shaft in. Regenerating less than the
        # losses (dc >= 0 while out < 0) recovers nothing: 0, never a negative or > 1 ratio.
        eff = out / dc if out > 0.0 else (dc / out if out < 0.0 and dc < 0.0 else 0.0)
        lim = float(self.drive.torque_limit_nm(w)) if w > 0 else self.drive.motor.max_torque_nm
        return {'torque_command_nm': self.command, 'torque_nm': t, 'speed_radps': w, 'torque_limit_nm': lim,
                **{kw: comp[k] for k, kw in _DRIVE_W}, 'output_w': out, 'dc_power_w': dc,
                'efficiency': eff, 'current_pk_a': i_pk, 'voltage_pk_v': v_pk,
                'voltage_limit_exceeded': float(v_pk > self.voltage_limit_v), 'available': 1.0}


class Plant:
    """Longitudinal dynamics and the battery."""

    def __init__(self, vehicle: VehicleParams, battery: BatteryParams, initial_speed_mps: float = 0.0):
        self.p = vehicle
        self.b = battery
        self.speed = initial_speed_mps
        self.distance = 0.0
        self.soc = battery.initial_soc
        self.charge_c = 0.0
        self.accel = 0.0

    def integrate(self, wheel_torque_nm: float, grade: float, dt_s: float) -> float:
        """Speed at the end of the step from m dv/dt = F - R(v_mean) (midpoint, solved exactly).

        Resistances are evaluated at the step-mean speed, so F v_mean dt equals the change of
        kinetic energy plus the road-load work: the same discretisation as the offline engine.
        The car cannot roll backwards: if the forces would reverse it, it stops (brake holds).
        """
        p = self.p
        v0 = self.speed
        th = math.atan(grade)
        drive = wheel_torque_nm / p.wheel_radius_m - p.mass_kg * p.gravity_mps2 * math.sin(th)
        roll = p.mass_kg * p.gravity_mps2 * p.rolling_coefficient * math.cos(th)
        if v0 <= 0.0 and drive <= roll:
            v1 = 0.0                                   # held at standstill
        else:
            # m (v1 - v0) / dt = drive - roll - k (v0 + v1)^2 / 4, a quadratic in s = v0 + v1
            k4 = 0.125 * p.air_density_kg_per_m3 * p.drag_coefficient * p.frontal_area_m2
            a1 = p.mass_kg / dt_s
            rhs = 2.0 * p.mass_kg * v0 / dt_s + drive - roll          # k4 s^2 + a1 s = rhs
            s_sum = 2.0 * rhs / (a1 + math.sqrt(a1 * a1 + 4.0 * k4 * rhs)) if rhs > 0 else 0.0
            v1 = max(s_sum - v0, 0.0)                  # it stops rather than rolls back
        self.accel = (v1 - v0) / dt_s
        self.distance += 0.5 * (v0 + v1) * dt_s
        self.speed = v1
        return v1

    def battery_step(self, dc_power_w: float, dt_s: float) -> dict[str, float]:
        i = float(bat.current_a(self.b, dc_power_w))
        self.charge_c += i * dt_s
        self.soc = float(bat.soc_after(self.b, self.b.initial_soc, self.charge_c))
        return {'dc_power_w': dc_power_w, 'current_a': i,
                'terminal_voltage_v': float(bat.terminal_voltage_v(self.b, i)),
                'loss_w': float(bat.loss_w(self.b, i)), 'chemical_power_w': float(bat.chemical_power_w(self.b, i)),
                'soc': self.soc, 'charge_drawn_c': self.charge_c}


@dataclass
class Accountant:
    """Energies by component (J), integrated step by step from the motors' reported losses."""
    battery: BatteryParams
    wheel_radius_m: float = 0.25
    energy_j: dict[str, float] = field(default_factory=lambda: dict.fromkeys(ENERGY_KEYS, 0.0))
    per_motor_j: dict[str, dict[str, float]] = field(default_factory=dict)
    steps: int = 0
    time_s: float = 0.0
    distance_m: float = 0.0
    beta_sum: float = 0.0
    beta_count: int = 0
    err_sq_sum: float = 0.0
    err_max: float = 0.0
    shortfall_j: float = 0.0
    over_voltage_s: float = 0.0
    faults: list = field(default_factory=list)

    def add(self, motors: dict[str, dict[str, float]], vcu: dict[str, float], dt_s: float) -> dict[str, float]:
        """One step: ``motors`` wheel -> MOTOR_FIELDS dict, ``vcu`` -> VCU_FIELDS dict.
        Returns the step's powers (W) by ENERGY_KEYS."""
        p = dict.fromkeys(DRIVE_KEYS, 0.0)
        wheel = 0.0
        over_v = False
        for name, m in motors.items():
            pm = self.per_motor_j.setdefault(name, dict.fromkeys(DRIVE_KEYS + ('output',), 0.0))
            for k, kw in _DRIVE_W:
                p[k] += m[kw]
                pm[k] += m[kw] * dt_s
            wheel += m['output_w']
            pm['output'] += m['output_w'] * dt_s
            over_v = over_v or m['voltage_limit_exceeded'] > 0
        p['pmsm_total'] = p['pmsm_copper'] + p['pmsm_iron'] + p['pmsm_friction']
        p['inverter_total'] = p['inverter_conduction'] + p['inverter_dead_time'] + p['inverter_switching']
        p['wheel_work'] = wheel
        dc = wheel + p['pmsm_total'] + p['inverter_total']
        i = float(bat.current_a(self.battery, dc))
        p['battery'] = float(bat.loss_w(self.battery, i))
        p['total_loss'] = p['pmsm_total'] + p['inverter_total'] + p['battery']
        p['battery_chemical'] = float(bat.chemical_power_w(self.battery, i))
        w = next(iter(motors.values()))['speed_radps']     # step-mean rotor speed
        speed = w * self.wheel_radius_m
        p['friction_brake'] = -vcu['friction_brake_nm'] * w
        for k in ENERGY_KEYS:
            self.energy_j[k] += p[k] * dt_s
        self.steps += 1
        self.time_s += dt_s
        self.distance_m += speed * dt_s
        if math.isfinite(vcu['beta']) and abs(vcu['motor_demand_nm'] - vcu['unmet_nm']) >= BETA_MIN_TORQUE_NM:
            self.beta_sum += vcu['beta']
            self.beta_count += 1
        e = vcu['tracking_error_mps']
        self.err_sq_sum += e * e
        self.err_max = max(self.err_max, abs(e))
        self.shortfall_j += max(vcu['unmet_nm'], 0.0) * w * dt_s
        if over_v:
            self.over_voltage_s += dt_s
        return p

    def summary(self, **extra) -> dict:
        e = self.energy_j
        tot = e['total_loss']
        return {
            **extra,
            'duration_s': self.time_s, 'distance_m': self.distance_m, 'steps': self.steps,
            'energy_j': dict(e),
            'mean_beta': self.beta_sum / self.beta_count if self.beta_count else math.nan,
            'loss_share': {'pmsm': e['pmsm_total'] / tot if tot else 0.0,
                           'inverter': e['inverter_total'] / tot if tot else 0.0,
                           'battery': e['battery'] / tot if tot else 0.0},
            'balance_residual_j': e['battery_chemical'] - e['wheel_work'] - e['total_loss'],
            'tracking_rms_error_mps': math.sqrt(self.err_sq_sum / self.steps) if self.steps else 0.0,
            'tracking_max_error_mps': self.err_max,
            'traction_shortfall_energy_j': self.shortfall_j,
            'time_over_voltage_limit_s': self.over_voltage_s,
            'per_motor_energy_j': {k: dict(v) for k, v in self.per_motor_j.items()},
            'faults': list(self.faults),
        }


def reference_points(cycle: Cycle, dt_s: float):
    """(time_s, speed_mps, grade, distance_m) arrays of the resampled cycle."""
    c = cycle.resampled(dt_s)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (c.speed_mps[1:] + c.speed_mps[:-1]) * np.diff(c.time_s))])
    return c.time_s, c.speed_mps, c.grade, dist


def simulate(cycle: Cycle, vehicle: VehicleParams, battery: BatteryParams, front: PmsmParams,
             rear: PmsmParams, inverter: InverterParams, strategy: str = 'elrs', dt_s: float = 0.1,
             gains: DriverGains = DriverGains(), time_constant_s: float = 0.01, max_steps: int | None = None):
    """The lockstep graph's computation in a plain loop. Returns (summary, speeds)."""
    t, v_ref, grade, _ = reference_points(cycle, dt_s)
    vcu = Vcu(vehicle, front, rear, inverter, strategy, gains)
    motors = {w: MotorSim(m, inverter, time_constant_s, battery.open_circuit_voltage_v)
              for w, m in zip(('fl', 'fr', 'rl', 'rr'), (front, front, rear, rear))}
    plant = Plant(vehicle, battery, float(v_ref[0]))
    acc = Accountant(battery, vehicle.wheel_radius_m)
    speeds = [plant.speed]
    n = len(t) - 1 if max_steps is None else min(max_steps, len(t) - 1)
    for k in range(n):
        v0 = plant.speed
        out = vcu.step(float(v_ref[k + 1]), float(v_ref[k]), v0, float(grade[k]), dt_s)
        w0 = v0 / vehicle.wheel_radius_m
        delivered = [motors[w].respond(out.motor_nm[i], w0, dt_s) for i, w in enumerate(motors)]
        v1 = plant.integrate(sum(delivered) + out.friction_brake_nm, float(grade[k]), dt_s)
        w1 = v1 / vehicle.wheel_radius_m
        states = {w: motors[w].losses(w0, w1, dt_s) for w in motors}
        plant.battery_step(sum(s['dc_power_w'] for s in states.values()), dt_s)
        acc.add(states, vcu_fields(out, v0, float(v_ref[k]), dt_s), dt_s)
        speeds.append(v1)
    return acc.summary(final_soc=plant.soc), np.array(speeds)


def vcu_fields(out: VcuOutput, speed_mps: float, ref_now_mps: float, dt_s: float,
               loop_index: float = 0.0) -> dict[str, float]:
    """The VCU_FIELDS of the graph's vcu/status message."""
    return {'step_s': dt_s, 'speed_reference_mps': ref_now_mps, 'speed_mps': speed_mps,
            'tracking_error_mps': out.tracking_error_mps,
            'wheel_torque_nm': out.wheel_torque_nm, 'motor_demand_nm': out.motor_demand_nm,
            'friction_brake_nm': out.friction_brake_nm, 'unmet_nm': out.unmet_nm, 'beta': out.beta,
            'integrator_nm': out.integrator_nm, 'feedforward_nm': out.feedforward_nm,
            'loop_index': float(loop_index),
            **{f'{w}_available': float(a) for w, a in zip(('fl', 'fr', 'rl', 'rr'), out.available)}}


def step_motor_states(drives, wheels, available, states: dict, speed_start_radps: float) -> dict[str, dict]:
    """The four MOTOR_FIELDS dicts the Accountant adds for a step: the reported state of each
    drive counted available that reported, else (failed, or silent for the step) the failed
    drive's state at the step-mean wheel speed of an answered drive (the step-start speed if none
    answered). Used by the loss accountant and by ``ev bag report`` alike."""
    w0 = speed_start_radps
    answered = [states[w] for w, a in zip(wheels, available) if a and w in states]
    w_mean = answered[0]['speed_radps'] if answered else w0
    return {w: (states[w] if available[i] and w in states
                else failed_drive_state(drives[i], w0, 2.0 * w_mean - w0))
            for i, w in enumerate(wheels)}


def failed_drive_state(drive: MotorDrive, speed_start_radps: float, speed_end_radps: float) -> dict[str, float]:
    """MOTOR_FIELDS of a failed drive over a step: it delivers its open-circuit drag (taken at
    the step-start speed, as the plant applies it) at the step-mean speed; that work is its loss
    (iron and friction in their open-circuit proportion); no DC power."""
    w0, w = speed_start_radps, 0.5 * (speed_start_radps + speed_end_radps)
    t = drive.open_circuit_drag_nm(w0)
    out = t * w
    iron, fric = drive.open_circuit_loss_w(w0)          # only for the split into iron and friction
    share = iron / (iron + fric) if iron + fric > 0 else 0.0
    loss = -out
    st = dict.fromkeys(MOTOR_STATE_KEYS, 0.0)
    st.update(torque_nm=t, speed_radps=w, pmsm_iron_w=share * loss, pmsm_friction_w=loss - share * loss,
              output_w=out, dc_power_w=0.0, available=0.0)
    return st
