"""vehicle_sim: the plant. Sums the motors' delivered torques and the friction brake, integrates
the longitudinal dynamics, and the battery from the motors' DC power. A drive the VCU marks
failed, or one that does not answer a step within motor_timeout_s, delivers its open-circuit
drag (an unpowered PMSM still spins with its wheel) and no DC power. Publishes odom
(nav_msgs/Odometry), joint_states (the four wheel joints) and battery (sensor_msgs/BatteryState)."""
from __future__ import annotations

import time

from rclpy.node import Node
from sensor_msgs.msg import BatteryState, JointState
from std_msgs.msg import Header
from nav_msgs.msg import Odometry

from ev_core import closed_loop as CL
from ev_core.drivetrain import Drivetrain
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py import intra
from ev_msgs_py.convert import ContractError
from ev_msgs_py.diagnostics import Diagnostics, StepWindow
from ev_msgs_py.node_main import run_node
from ev_msgs_py.params_ros import declare_section, float_param


ANSWER_WINDOW_STEPS = 100      # a failed drive's answer this many steps back still shows it is alive


class VehicleSimNode(Node):
    def __init__(self, node_name: str = 'vehicle_sim', **kwargs):
        super().__init__(node_name, **kwargs)
        self.vehicle = declare_section(self, 'vehicle', 'vehicle')
        self.battery = declare_section(self, 'battery', 'battery')
        front = declare_section(self, 'motor', 'pmsm1', prefix='front_motor')
        rear = declare_section(self, 'motor', 'pmsm2', prefix='rear_motor')
        inverter = declare_section(self, 'inverter', 'inverter')
        self.drives = Drivetrain.four_wheel(front, rear, inverter).drives   # a failed drive's drag
        self.motor_timeout_s = float_param(self, 'motor_timeout_s', 5.0,
                                           'a motor that does not answer a step within this wall time '
                                           'counts as failed for it (no torque, open-circuit drag)', 1e-3, 3600.0)
        self.first_answer_timeout_s = float_param(
            self, 'first_answer_timeout_s', 10.0, 'the wait for a motor not heard from yet on a topic (at the start '
            'DDS discovery can take seconds to match a pair of endpoints in two other processes)', 1e-3, 3600.0)
        self.heard: tuple[set[int], set[int]] = (set(), set())    # motors heard on joint_state / state
        self.core: CL.Plant | None = None
        self.refs: dict[int, list[float]] = {}
        self.status: dict[int, tuple[float, tuple[bool, ...]]] = {}   # stamp -> (friction brake, available)
        self.waiting_since: dict[int, float] = {}
        self.torques: dict[int, dict[int, float]] = {}
        self.dc: dict[int, dict[int, float]] = {}
        self.angles = [0.0] * 4
        self.state_ns = -1                    # stamp of the last published state
        self.last_state_msgs: tuple = ()
        self.last_battery: tuple[int, BatteryState] | None = None
        # step stamp -> (end stamp, motors whose DC power the battery waits for, wall time integrated)
        self.integrated: dict[int, tuple[int, tuple[int, ...], float]] = {}
        self.window = StepWindow()
        self.diag = Diagnostics(self)
        self.pub_odom = intra.publisher(self, Odometry, C.ODOM, C.STEP_QOS)
        self.pub_joints = intra.publisher(self, JointState, C.JOINT_STATES, C.STEP_QOS)
        self.pub_battery = intra.publisher(self, BatteryState, C.BATTERY, C.STEP_QOS)
        self.pub_timeouts = intra.publisher(self, Header, C.MOTOR_TIMEOUTS, C.STEP_QOS)
        self.pub_answering = intra.publisher(self, Header, C.MOTOR_ANSWERING, C.STEP_QOS)
        self.failed: set[int] = set()        # drives the VCU's newest status marks failed
        self.last_step = (-1, 0)             # (stamp, dt) of the step integrated last
        self.answered_seen: set[tuple[int, int]] = set()
        g = self.diag.guard
        intra.subscription(self, JointState, C.REFERENCE, g(self.on_reference, C.REFERENCE), C.STEP_QOS)
        intra.subscription(self, JointState, C.VCU_STATUS, g(self.on_status, C.VCU_STATUS), C.STEP_QOS)
        for i, w in enumerate(C.WHEELS):
            intra.subscription(self, JointState, C.motor_joint_topic(w),
                                     g(lambda m, i=i: self.on_motor_joint(i, m), C.motor_joint_topic(w)), C.STEP_QOS)
            intra.subscription(self, JointState, C.motor_state_topic(w),
                                     g(lambda m, i=i: self.on_motor_state(i, m), C.motor_state_topic(w)), C.STEP_QOS)
        self.create_timer(min(0.05, self.motor_timeout_s / 4), self.check_timeouts)

    def publish_state(self, ns: int, wheel_torques):
        p = self.core
        w = p.speed / self.vehicle.wheel_radius_m
        old = self.last_state_msgs or (None, None)
        msgs = (X.odometry(ns, p.distance, p.speed, p.accel, self.grade, msg=old[0]),
                X.joint_states(ns, self.angles, [w] * 4, wheel_torques, msg=old[1]))
        self.pub_odom.publish(msgs[0])
        self.pub_joints.publish(msgs[1])
        self.state_ns = ns
        self.last_state_msgs = msgs

    def on_reference(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        if self.core is not None and (ns in self.refs or ns < self.state_ns):
            # a repeated step: repeat what this node said for it
            for m, pub in zip(self.last_state_msgs, (self.pub_odom, self.pub_joints)):
                pub.publish(m)
            if self.last_battery:
                self.pub_battery.publish(self.last_battery[1])
            return
        self.window.check(ns, 'reference')
        ref = X.read_reference(msg)
        if self.core is None:                 # first step: start at the reference speed
            if ref[0] < 0.0:
                raise ContractError(f'speed_reference_mps = {ref[0]} is negative')
            self.core = CL.Plant(self.vehicle, self.battery, ref[0])
            self.grade = ref[3]
            self.refs[ns] = ref
            self.publish_state(ns, [0.0] * 4)
            self.window.advance(ns, int(round(ref[2] * X.NS)))
            return
        self.refs[ns] = ref
        self.try_integrate(ns)

    def on_status(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        if ns in self.status or ns in self.integrated or ns < self.state_ns:
            return                                          # a repeat
        self.window.check(ns, 'vcu/status')
        v = X.read_labelled(msg, C.VCU_FIELDS, allow_nan=('beta',))
        avail = tuple(v[C.VCU_FIELDS.index(f'{w}_available')] > 0.5 for w in C.WHEELS)
        self.status[ns] = (v[C.VCU_FIELDS.index('friction_brake_nm')], avail)
        self.failed = {i for i in range(4) if not avail[i]}
        self.waiting_since[ns] = time.monotonic()
        self.try_integrate(ns)

    def on_motor_joint(self, i: int, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        t = X.read_motor_joint(msg, C.WHEEL_JOINTS[i])
        if (i in self.failed and (i, ns) not in self.answered_seen
                and 0 <= self.state_ns - ns <= ANSWER_WINDOW_STEPS * self.last_step[1]):
            # a drive marked failed answers a recent step: said to the VCU, which re-admits it.
            # (It is not waited for, so on a loaded machine it can lag the graph by many steps;
            # once taken back, the plant waits for it and it catches up.)
            self.answered_seen.add((i, ns))
            self.pub_answering.publish(X.event(ns, C.WHEELS[i]))
        if ns < self.state_ns or ns in self.integrated:
            return                                          # a repeat, or too late
        self.window.check(ns, f'motors/{C.WHEELS[i]}/joint_state')
        self.heard[0].add(i)
        self.torques.setdefault(ns, {}).setdefault(i, t)
        self.try_integrate(ns)

    def try_integrate(self, ns: int, timed_out: bool = False):
        if ns in self.integrated or ns != self.state_ns or ns not in self.refs or ns not in self.status:
            return
        brake, avail = self.status[ns]
        tq = self.torques.get(ns, {})
        missing = [i for i in range(4) if avail[i] and i not in tq]
        if missing and not timed_out:
            return
        for i in missing:
            self.diag.error(f'motor {C.WHEELS[i]} silent',
                            f'motor {C.WHEELS[i]} did not answer step {ns / X.NS:.2f} s within '
                            f'{self.motor_timeout_s:g} s: no torque (open-circuit drag)')
            self.pub_timeouts.publish(X.event(ns, C.WHEELS[i]))
        ref = self.refs[ns]
        dt = ref[2]
        self.grade = ref[3]
        del self.status[ns]
        self.waiting_since.pop(ns, None)
        self.torques.pop(ns, None)
        r = self.vehicle.wheel_radius_m
        w0 = self.core.speed / r
        answered = tuple(i for i in range(4) if avail[i] and i in tq)
        torques = [tq[i] if i in answered else self.drives[i].open_circuit_drag_nm(w0) for i in range(4)]
        self.core.integrate(sum(torques) + brake, self.grade, dt)
        w1 = self.core.speed / r
        for i in range(4):
            self.angles[i] = (self.angles[i] + 0.5 * (w0 + w1) * dt) % 6.283185307179586
        end = ns + int(round(dt * X.NS))
        self.last_step = (ns, int(round(dt * X.NS)))
        if self.answered_seen:
            oldest = ns - ANSWER_WINDOW_STEPS * self.last_step[1]
            self.answered_seen = {k for k in self.answered_seen if k[1] >= oldest}
        self.integrated[ns] = (end, answered, time.monotonic())   # until its battery step
        self.window.advance(end, int(round(dt * X.NS)))
        self.publish_state(end, [t + brake / 4 for t in torques])
        self.try_battery(ns)

    def on_motor_state(self, i: int, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        vals = X.read_labelled(msg, C.MOTOR_FIELDS)
        if self.last_battery and ns < self.last_battery[0]:
            return                                          # a repeat of a step already closed
        self.heard[1].add(i)
        self.dc.setdefault(ns, {}).setdefault(i, vals[_DC])
        self.try_battery(ns)

    def try_battery(self, ns: int, timed_out: bool = False):
        if ns not in self.integrated:
            return
        end, answered, _ = self.integrated[ns]
        dc = self.dc.get(ns, {})
        missing = [i for i in answered if i not in dc]
        if missing and not timed_out:
            return
        for i in missing:
            self.diag.error(f'motor {C.WHEELS[i]} silent',
                            f'motor {C.WHEELS[i]} sent no state for step {ns / X.NS:.2f} s: no DC power counted')
        del self.integrated[ns]
        self.dc.pop(ns, None)
        self.refs.pop(ns, None)
        for k in [k for k in self.dc if k < ns]:
            del self.dc[k]
        dt = (end - ns) / X.NS
        b = self.core.battery_step(sum(dc[i] for i in answered if i in dc), dt)
        msg = X.battery_state(end, b['terminal_voltage_v'], b['current_a'], b['soc'], self.battery.capacity_ah,
                              msg=self.last_battery[1] if self.last_battery else None)
        self.pub_battery.publish(msg)
        self.last_battery = (end, msg)
        p = self.core
        self.diag.step(ns, lambda: {'sim_time_s': ns / X.NS, 'speed_mps': p.speed, 'distance_m': p.distance,
                                    'battery_power_w': b['dc_power_w'], 'battery_current_a': b['current_a'],
                                    'soc': b['soc'], 'grade': self.grade})

    def check_timeouts(self):
        """A step waiting for a motor longer than motor_timeout_s goes on without it
        (first_answer_timeout_s while a motor it waits for has not been heard on that topic yet)."""
        now = time.monotonic()
        ns = self.state_ns
        t0 = self.waiting_since.get(ns)
        if t0 is not None and ns in self.status:
            avail, tq = self.status[ns][1], self.torques.get(ns, {})
            wait = self._timeout(i for i in range(4) if avail[i] and i not in tq and i not in self.heard[0])
            if now - t0 > wait:
                self.try_integrate(ns, timed_out=True)
        for ns in sorted(self.integrated):
            _, answered, t1 = self.integrated[ns]
            dc = self.dc.get(ns, {})
            if now - t1 > self._timeout(i for i in answered if i not in dc and i not in self.heard[1]):
                self.try_battery(ns, timed_out=True)
            else:
                break

    def _timeout(self, unheard) -> float:
        return max(self.motor_timeout_s, self.first_answer_timeout_s) if any(True for _ in unheard) else self.motor_timeout_s


_DC = C.MOTOR_FIELDS.index('dc_power_w')

def main(args=None):
    return run_node(VehicleSimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
