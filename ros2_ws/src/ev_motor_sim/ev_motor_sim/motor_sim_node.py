"""motor_sim: one wheel's PMSM + inverter. Applies its torque command within the limits with a
first-order response, reports the step-mean torque (motors/<wheel>/joint_state), then, once the
plant has the speed at the end of the step, the step's losses by component (motors/<wheel>/state)."""
from __future__ import annotations

from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState

from ev_core import closed_loop as CL
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py import intra
from ev_msgs_py.diagnostics import OK, Diagnostics, StepWindow
from ev_msgs_py.node_main import run_node
from ev_msgs_py.params_ros import declare_section, float_param


class MotorSimNode(Node):
    def __init__(self, node_name: str = 'motor_sim', **kwargs):
        super().__init__(node_name, **kwargs)
        self.wheel = self.declare_parameter('wheel', 'fl', ParameterDescriptor(
            description='fl, fr, rl or rr', read_only=True)).value
        if self.wheel not in C.WHEELS:
            raise ValueError(f"parameter 'wheel': expected one of {', '.join(C.WHEELS)}, got {self.wheel!r}")
        self.index = C.WHEELS.index(self.wheel)
        motor = declare_section(self, 'motor', 'pmsm1' if self.index < 2 else 'pmsm2')
        inverter = declare_section(self, 'inverter', 'inverter')
        tau = float_param(self, 'time_constant_s', 0.01, 'first-order torque response time constant', 0.0, 10.0)
        dc = float_param(self, 'dc_voltage_v', 53.0, 'DC bus voltage for the voltage-limit check', 1.0, 1e4)
        self.radius = float_param(self, 'wheel_radius_m', 0.25, 'wheel radius (speed from joint_states)', 1e-3, 10.0)
        self.core = CL.MotorSim(motor, inverter, tau, dc)
        self.joint = C.WHEEL_JOINTS[self.index]
        self.speeds: dict[int, float] = {}
        self.commands: dict[int, float] = {}
        self.steps: dict[int, float] = {}
        self.pending: tuple[int, int, float] | None = None     # (stamp, dt, start speed) of step in flight
        self.last_joint: tuple[int, JointState] | None = None
        self.last_state: tuple[int, JointState, int] | None = None
        self._joint = self._state = None          # the outgoing messages, refilled each step
        self.window = StepWindow()
        self.diag = Diagnostics(self)
        self.pub_joint = intra.publisher(self, JointState, C.motor_joint_topic(self.wheel), C.STEP_QOS)
        self.pub_state = intra.publisher(self, JointState, C.motor_state_topic(self.wheel), C.STEP_QOS)
        g = self.diag.guard
        intra.subscription(self, JointState, C.COMMAND, g(self.on_command, C.COMMAND), C.STEP_QOS)
        intra.subscription(self, JointState, C.JOINT_STATES, g(self.on_joint_states, C.JOINT_STATES), C.STEP_QOS)
        intra.subscription(self, JointState, C.REFERENCE, g(self.on_reference, C.REFERENCE), C.STEP_QOS)

    def on_command(self, msg: JointState):
        ns, motor, _ = X.read_command(msg)
        if self.last_joint and ns == self.last_joint[0]:
            self.pub_joint.publish(self.last_joint[1])
            if self.last_state and self.last_state[0] == ns:
                self.pub_state.publish(self.last_state[1])
            return
        self.window.check(ns, 'command')
        if ns in self.commands:
            self.diag.flag(OK, 'duplicate command', 'duplicate command ignored (first one kept)')
        self.commands.setdefault(ns, motor[self.index])
        self.try_respond(ns)

    def on_joint_states(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        speed = X.read_wheel_velocities(msg)[self.index]
        if self.pending is None and self.last_state and self.last_state[2] == ns:
            self.pub_state.publish(self.last_state[1])          # repeated step: repeat
            return
        self.window.check(ns, 'joint_states')
        if ns in self.speeds:
            self.try_respond(ns)
            return
        self.speeds[ns] = speed
        if self.pending and ns > self.pending[0]:
            k_ns, _, w0 = self.pending
            self.pending = None
            st = self.core.losses(w0, speed, (ns - k_ns) / X.NS)
            out = self._state = X.labelled(k_ns, C.MOTOR_FIELDS, [st[f] for f in C.MOTOR_FIELDS],
                                           frame_id=self.joint, msg=self._state)
            self.pub_state.publish(out)
            self.last_state = (k_ns, out, ns)
            if st['voltage_limit_exceeded']:
                self.diag.warn('voltage limit', f"stator voltage {st['voltage_pk_v']:.1f} V above the inverter limit "
                                                f'{self.core.voltage_limit_v:.1f} V')
            self.diag.step(k_ns, lambda: {'sim_time_s': k_ns / X.NS, 'torque_nm': st['torque_nm'],
                                          'speed_radps': st['speed_radps'], 'torque_limit_nm': st['torque_limit_nm'],
                                          'loss_w': st['dc_power_w'] - st['output_w'], 'efficiency': st['efficiency']})
        self.try_respond(ns)

    def on_reference(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        if self.last_joint and ns <= self.last_joint[0]:
            return                                               # a repeat, or older
        self.window.check(ns, 'reference')
        self.steps.setdefault(ns, X.read_reference(msg)[2])
        self.try_respond(ns)

    def try_respond(self, ns: int):
        if self.pending or ns not in self.commands or ns not in self.speeds or ns not in self.steps:
            return
        cmd = self.commands.pop(ns)
        dt = self.steps.pop(ns)
        w0 = self.speeds[ns]
        for d in (self.speeds, self.steps, self.commands):
            for k in [k for k in d if k < ns]:
                del d[k]
        mean = self.core.respond(cmd, w0, dt)
        if self.core.command != cmd:
            self.diag.warn('torque limit', f'torque command {cmd:.1f} N m clamped to {self.core.command:.1f} N m')
        out = self._joint = X.motor_joint(ns, self.joint, self.core.angle_rad, w0, mean, msg=self._joint)
        self.pub_joint.publish(out)
        self.last_joint = (ns, out)
        self.pending = (ns, 0, w0)
        self.window.advance(ns, int(round(dt * X.NS)))

def main(args=None):
    return run_node(MotorSimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
