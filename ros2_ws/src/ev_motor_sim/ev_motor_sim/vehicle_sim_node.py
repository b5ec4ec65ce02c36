"""vehicle_sim: the plant. Sums the motors' delivered torques and the friction brake, integrates
the longitudinal dynamics, and the battery from the motors' DC power. Publishes odom
(nav_msgs/Odometry), joint_states (the four wheel joints) and battery (sensor_msgs/BatteryState)."""
from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import BatteryState, JointState
from nav_msgs.msg import Odometry

from ev_core import closed_loop as CL
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py.node_main import run_node
from ev_msgs_py.params_ros import declare_section


class VehicleSimNode(Node):
    def __init__(self, node_name: str = 'vehicle_sim', **kwargs):
        super().__init__(node_name, **kwargs)
        self.vehicle = declare_section(self, 'vehicle', 'vehicle')
        self.battery = declare_section(self, 'battery', 'battery')
        self.core: CL.Plant | None = None
        self.refs: dict[int, list[float]] = {}
        self.brakes: dict[int, float] = {}
        self.torques: dict[int, dict[int, float]] = {}
        self.dc: dict[int, dict[int, float]] = {}
        self.angles = [0.0] * 4
        self.state_ns = -1                    # stamp of the last published state
        self.last_state_msgs: tuple = ()
        self.last_battery: tuple[int, BatteryState] | None = None
        self.integrated: dict[int, int] = {}  # step stamp -> end stamp
        self.pub_odom = self.create_publisher(Odometry, C.ODOM, C.STEP_QOS)
        self.pub_joints = self.create_publisher(JointState, C.JOINT_STATES, C.STEP_QOS)
        self.pub_battery = self.create_publisher(BatteryState, C.BATTERY, C.STEP_QOS)
        self.create_subscription(JointState, C.REFERENCE, self.on_reference, C.STEP_QOS)
        self.create_subscription(JointState, C.COMMAND, self.on_command, C.STEP_QOS)
        for i, w in enumerate(C.WHEELS):
            self.create_subscription(JointState, C.motor_joint_topic(w), lambda m, i=i: self.on_motor_joint(i, m), C.STEP_QOS)
            self.create_subscription(JointState, C.motor_state_topic(w), lambda m, i=i: self.on_motor_state(i, m), C.STEP_QOS)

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
        ref = X.read_labelled(msg, C.REFERENCE_FIELDS)
        if self.core is None:                 # first step: start at the reference speed
            self.core = CL.Plant(self.vehicle, self.battery, ref[0])
            self.grade = ref[3]
            self.refs[ns] = ref
            self.publish_state(ns, [0.0] * 4)
            return
        if ns in self.refs or ns < self.state_ns:
            # a repeated step: repeat what this node said for it
            for m, pub in zip(self.last_state_msgs, (self.pub_odom, self.pub_joints)):
                pub.publish(m)
            if self.last_battery:
                self.pub_battery.publish(self.last_battery[1])
            return
        self.refs[ns] = ref
        self.try_integrate(ns)

    def on_command(self, msg: JointState):
        ns, _, brake = X.read_command(msg)
        self.brakes[ns] = sum(brake)
        self.try_integrate(ns)

    def on_motor_joint(self, i: int, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        self.torques.setdefault(ns, {})[i] = msg.effort[0]
        self.try_integrate(ns)

    def try_integrate(self, ns: int):
        tq = self.torques.get(ns)
        if (ns in self.integrated or ns != self.state_ns or ns not in self.refs or ns not in self.brakes
                or tq is None or len(tq) < 4):
            return
        ref = self.refs[ns]
        dt = ref[2]
        self.grade = ref[3]
        torques = [tq[i] for i in range(4)]
        brake = self.brakes.pop(ns)
        del self.torques[ns]
        w0 = self.core.speed / self.vehicle.wheel_radius_m
        self.core.integrate(sum(torques) + brake, self.grade, dt)
        w1 = self.core.speed / self.vehicle.wheel_radius_m
        for i in range(4):
            self.angles[i] = (self.angles[i] + 0.5 * (w0 + w1) * dt) % 6.283185307179586
        end = ns + int(round(dt * X.NS))
        self.integrated[ns] = end           # until its battery step (which may come after step k+1)
        self.publish_state(end, [t + brake / 4 for t in torques])
        self.try_battery(ns)

    def on_motor_state(self, i: int, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        vals = X.read_labelled(msg, C.MOTOR_FIELDS)
        self.dc.setdefault(ns, {})[i] = vals[C.MOTOR_FIELDS.index('dc_power_w')]
        self.try_battery(ns)

    def try_battery(self, ns: int):
        dc = self.dc.get(ns)
        if ns not in self.integrated or dc is None or len(dc) < 4:
            return
        del self.dc[ns]
        self.refs.pop(ns, None)
        end = self.integrated.pop(ns)
        dt = (end - ns) / X.NS
        b = self.core.battery_step(sum(dc[i] for i in range(4)), dt)
        msg = X.battery_state(end, b['terminal_voltage_v'], b['current_a'], b['soc'], self.battery.capacity_ah,
                              msg=self.last_battery[1] if self.last_battery else None)
        self.pub_battery.publish(msg)
        self.last_battery = (end, msg)


def main(args=None):
    return run_node(VehicleSimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
