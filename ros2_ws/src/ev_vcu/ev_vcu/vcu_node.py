"""vcu: driver PI controller (anti-windup, road-load feedforward), brake blending and the torque
split (elrs, ass, fixed beta) within the motors' limits. One command per reference step."""
from __future__ import annotations

import dataclasses

from rclpy.node import Node
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ev_core import closed_loop as CL
from ev_core.split import parse_strategy
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py import intra
from ev_msgs_py.diagnostics import OK, Diagnostics, StepWindow
from ev_msgs_py.node_main import run_node
from ev_msgs_py.params_ros import declare_section, float_param, tunable


class VcuNode(Node):
    def __init__(self, node_name: str = 'vcu', **kwargs):
        super().__init__(node_name, **kwargs)
        vehicle = declare_section(self, 'vehicle', 'vehicle')
        front = declare_section(self, 'motor', 'pmsm1', prefix='front_motor')
        rear = declare_section(self, 'motor', 'pmsm2', prefix='rear_motor')
        inverter = declare_section(self, 'inverter', 'inverter')
        strategy = self.declare_parameter('strategy', 'elrs', ParameterDescriptor(
            description='elrs, ass, or fixed', read_only=True)).value
        beta = float_param(self, 'beta', 0.5, 'front share for strategy fixed', 0.0, 1.0)
        if strategy == 'fixed':
            strategy = f'beta={beta}'
        parse_strategy(strategy)
        gains = CL.DriverGains(
            # the PI gains are tunable at runtime (ros2 param set), checked by check_gains
            kp_nm_per_mps=float_param(self, 'kp_nm_per_mps', 150.0, 'PI proportional gain', 0.0, 1e6, read_only=False),
            ki_nm_per_m=float_param(self, 'ki_nm_per_m', 30.0, 'PI integral gain', 0.0, 1e6, read_only=False),
            integrator_limit_nm=float_param(self, 'integrator_limit_nm', 200.0, 'anti-windup clamp', 0.0, 1e6,
                                            read_only=False),
            feedforward=self.declare_parameter('feedforward', True, ParameterDescriptor(
                description='road-load feedforward on', read_only=True)).value)
        self.core = CL.Vcu(vehicle, front, rear, inverter, strategy, gains)
        tunable(self, ('kp_nm_per_mps', 'ki_nm_per_m', 'integrator_limit_nm'), self.set_gains, self.check_gains)
        self.radius_m = vehicle.wheel_radius_m
        self.stale_steps = self.declare_parameter('motor_stale_steps', 3, ParameterDescriptor(
            description='a motor that has not answered for this many steps is marked failed',
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)], read_only=True)).value
        self.recover_steps = self.declare_parameter('motor_recover_steps', 3, ParameterDescriptor(
            description='a failed motor that answers this many steps in a row is taken into the split '
            'again (0: a failed motor stays failed)',
            integer_range=[IntegerRange(from_value=0, to_value=100000, step=1)], read_only=True)).value
        self.tracking_tol_mps = float_param(self, 'tracking_tolerance_mps', 0.894, 'WARN above this speed error (2 mph)', 0.0, 100.0)
        self.refs: dict[int, list[float]] = {}
        self.odom: dict[int, float] = {}
        self.last: tuple[int, JointState, JointState] | None = None
        self._cmd = self._status = None          # the outgoing messages, refilled each step
        self.silent_last: list[int | None] = [None] * 4   # last step the plant went on without the motor
        self.silent_run = [0] * 4                           # ... and how many steps in a row
        self.answer_last: list[int | None] = [None] * 4   # last step a failed motor answered
        self.answer_run = [0] * 4                           # ... and how many steps in a row
        self.window = StepWindow()
        self.diag = Diagnostics(self)
        self.pub_cmd = intra.publisher(self, JointState, C.COMMAND, C.STEP_QOS)
        self.pub_status = intra.publisher(self, JointState, C.VCU_STATUS, C.STEP_QOS)
        g = self.diag.guard
        intra.subscription(self, JointState, C.REFERENCE, g(self.on_reference, C.REFERENCE), C.STEP_QOS)
        intra.subscription(self, JointState, C.JOINT_STATES, g(self.on_wheels, C.JOINT_STATES), C.STEP_QOS)
        intra.subscription(self, Header, C.MOTOR_TIMEOUTS, g(self.on_motor_timeout, C.MOTOR_TIMEOUTS), C.STEP_QOS)
        intra.subscription(self, Header, C.MOTOR_ANSWERING, g(self.on_motor_answering, C.MOTOR_ANSWERING), C.STEP_QOS)

    @staticmethod
    def check_gains(g) -> str | None:
        """Cross-field rule of a runtime gain change (each value is already finite and in range)."""
        if g['ki_nm_per_m'] > 0.0 and g['integrator_limit_nm'] == 0.0:
            return (f"ki_nm_per_m = {g['ki_nm_per_m']:g} has no effect with integrator_limit_nm = 0 "
                    f"(set ki_nm_per_m to 0 too, or the limit above 0)")
        return None

    def set_gains(self, new: dict) -> None:
        """Apply accepted gains to the core from the next step; the integrator obeys a lower clamp at once."""
        self.core.gains = dataclasses.replace(self.core.gains, **new)
        lim = self.core.gains.integrator_limit_nm
        self.core.integrator = min(max(self.core.integrator, -lim), lim)

    def on_reference(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        if self.last and ns == self.last[0]:          # a repeated step: repeat the answer
            self.pub_cmd.publish(self.last[1])
            self.pub_status.publish(self.last[2])
            return
        self.window.check(ns, 'reference')
        ref = X.read_reference(msg)
        if ns in self.refs:
            self.diag.flag(OK, 'duplicate reference', 'duplicate reference ignored')
        self.refs.setdefault(ns, ref)
        self.try_step(ns)

    def on_wheels(self, msg: JointState):
        """Car speed from the wheel speeds (mean of the four, times the wheel radius)."""
        ns = X.stamp_ns(msg.header.stamp)
        if self.last and ns == self.last[0]:
            return
        self.window.check(ns, 'joint_states')
        speed = X.read_wheel_speeds(msg) * self.radius_m
        self.odom.setdefault(ns, speed)
        self.try_step(ns)

    def on_motor_timeout(self, msg: Header):
        """The plant went on without a motor for a step: count consecutive silent steps."""
        i, ns = X.read_motor_timeout(msg)
        self._count(self.silent_last, self.silent_run, i, ns)

    def on_motor_answering(self, msg: Header):
        """A motor marked failed answered a step: count consecutive answered steps."""
        i, ns = X.read_motor_timeout(msg)
        if not self.core.available[i]:
            self._count(self.answer_last, self.answer_run, i, ns)

    def _count(self, last_ns: list, run: list, i: int, ns: int) -> None:
        last = last_ns[i]
        if last is not None and ns <= last:
            return                                          # a repeat
        dt_ns = self.window.dt_ns
        run[i] = run[i] + 1 if last is not None and dt_ns and ns - last == dt_ns else 1
        last_ns[i] = ns

    def check_motors(self):
        """Mark a motor failed after ``motor_stale_steps`` consecutive steps without an answer;
        take a failed one back after ``motor_recover_steps`` consecutive answered steps."""
        for i, w in enumerate(C.WHEELS):
            if self.core.available[i] and self.silent_run[i] >= self.stale_steps:
                self.core.mark_failed(i)
                text = (f'motor {w} failed: no answer for {self.silent_run[i]} steps (last asked at '
                        f'{self.silent_last[i] / X.NS:.2f} s); split over {sum(self.core.available)} motors')
                self.get_logger().error(text)
                self.diag.error(f'motor {w} failed', text)
                self.answer_last[i], self.answer_run[i] = None, 0
            elif (not self.core.available[i] and self.recover_steps
                    and self.answer_run[i] >= self.recover_steps):
                self.core.mark_available(i)
                text = (f'motor {w} answers again ({self.answer_run[i]} steps in a row, last '
                        f'{self.answer_last[i] / X.NS:.2f} s): back in the split of {sum(self.core.available)} motors')
                self.get_logger().warn(text)
                self.diag.warn(f'motor {w} re-admitted', text)
                self.silent_last[i], self.silent_run[i] = None, 0
                self.answer_last[i], self.answer_run[i] = None, 0

    def try_step(self, ns: int):
        if ns not in self.refs or ns not in self.odom:
            return
        ref = self.refs.pop(ns)
        speed = self.odom.pop(ns)
        for d in (self.refs, self.odom):            # anything older is stale
            for k in [k for k in d if k < ns]:
                del d[k]
        v_now, v_next, dt, grade = ref[0], ref[1], ref[2], ref[3]
        dt_ns = int(round(dt * X.NS))
        self.check_motors()
        out = self.core.step(v_next, v_now, speed, grade, dt)
        cmd = self._cmd = X.command(ns, out.motor_nm, out.brake_nm, msg=self._cmd)
        f = CL.vcu_fields(out, speed, v_now, dt, ref[6])
        status = self._status = X.labelled(ns, C.VCU_FIELDS, [f[k] for k in C.VCU_FIELDS], msg=self._status)
        self.pub_cmd.publish(cmd)
        self.pub_status.publish(status)
        self.last = (ns, cmd, status)
        self.window.advance(ns, dt_ns)
        d = self.diag
        if out.unmet_nm > 1e-9:
            d.warn('torque limit', f'motor torque limit binding: {out.unmet_nm:.1f} N m unmet')
        if out.motor_demand_nm < 0.0 and out.friction_brake_nm < (1.0 - self.core.vehicle.regen_share) * out.wheel_torque_nm - 1e-9:
            d.warn('regen limited', 'regeneration limited by the motors: friction brake takes more than its share')
        if abs(out.tracking_error_mps) > self.tracking_tol_mps:
            d.warn('tracking', f'tracking error {out.tracking_error_mps:+.2f} m/s above {self.tracking_tol_mps:g} m/s')
        d.step(ns, lambda: {'sim_time_s': ns / X.NS, 'speed_mps': speed, 'speed_reference_mps': v_now,
                            'tracking_error_mps': out.tracking_error_mps, 'wheel_torque_nm': out.wheel_torque_nm,
                            'unmet_nm': out.unmet_nm, 'beta': out.beta, 'strategy': self.core.strategy,
                            'motors_available': ' '.join(w for w, a in zip(C.WHEELS, out.available) if a)})

def main(args=None):
    return run_node(VcuNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
