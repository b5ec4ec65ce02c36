"""Typed conversions between core quantities and the standard messages of the contract."""
from __future__ import annotations

import json
import math
from array import array
from typing import Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState, JointState
from std_msgs.msg import Header

from .contract import COMMAND_NAMES, REFERENCE_FIELDS, WHEEL_JOINTS, WHEELS

NS = 1_000_000_000


class ContractError(ValueError):
    """A message that does not follow the contract (wrong labels, length, non-finite values)."""


def time_msg(ns: int) -> Time:
    return Time(sec=ns // NS, nanosec=ns % NS)


def stamp_ns(stamp) -> int:
    return stamp.sec * NS + stamp.nanosec


def seconds(ns: int) -> float:
    return ns / NS


# Builders take an optional ``msg`` to refill: a node keeps one message per publisher and only
# sets the stamp and the values each step (the names are set once). Building a message afresh
# costs several microseconds per field through the generated setters' checks; refilling with
# array('d') values costs about one. A refilled message is the node's last one, which is what a
# node repeats when a step is re-sent.

def set_stamp(header, ns: int) -> None:
    st = header.stamp
    st.sec = ns // NS
    st.nanosec = ns % NS


def labelled(ns: int, labels: Sequence[str], values: Sequence[float], frame_id: str = '',
             msg: JointState | None = None) -> JointState:
    if msg is None:
        msg = JointState()
        msg.header.frame_id = frame_id
        msg.name = list(labels)
    set_stamp(msg.header, ns)
    msg.position = array('d', values)
    return msg


def read_labelled(msg: JointState, labels: Sequence[str], allow_nan: Sequence[str] = ()) -> list[float]:
    """Values of a labelled vector in ``labels`` order; checks labels, length and finiteness
    (NaN is accepted only for the labels in ``allow_nan``)."""
    if len(msg.name) != len(labels) or len(msg.position) != len(labels):
        raise ContractError(f'expected {len(labels)} labelled values, got {len(msg.name)} names and '
                            f'{len(msg.position)} values')
    if msg.name != list(labels):
        bad = next(i for i, (a, b) in enumerate(zip(msg.name, labels)) if a != b)
        raise ContractError(f'label {bad} is {msg.name[bad]!r}, expected {labels[bad]!r}')
    return _finite(msg.position.tolist(), labels, '{} = {} is not finite', allow_nan)


def _finite(values: list[float], names: Sequence[str], text: str, allow_nan: Sequence[str] = ()) -> list[float]:
    """``values`` if all are finite (NaN allowed for ``allow_nan``), else ContractError naming
    the first bad one with ``text.format(name, value)``. One C pass (sum) for the common case."""
    if not math.isfinite(sum(values)):
        for n, v in zip(names, values):
            if not math.isfinite(v) and not (math.isnan(v) and n in allow_nan):
                raise ContractError(text.format(n, v))
    return values


def read_reference(msg: JointState) -> list[float]:
    """A reference step's REFERENCE_FIELDS values, checked: labels, finite, step_s > 0."""
    ref = read_labelled(msg, REFERENCE_FIELDS)
    if not ref[2] > 0.0:
        raise ContractError(f'step_s = {ref[2]} must be > 0')
    return ref


def as_dict(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position))


def command(ns: int, motor_nm: Sequence[float], brake_nm: Sequence[float], msg: JointState | None = None) -> JointState:
    if msg is None:
        msg = JointState()
        msg.name = list(COMMAND_NAMES)
    set_stamp(msg.header, ns)
    e = array('d', motor_nm)
    e.extend(brake_nm)
    msg.effort = e
    return msg


def read_command(m: JointState) -> tuple[int, list[float], list[float]]:
    if m.name != list(COMMAND_NAMES) or len(m.effort) != len(COMMAND_NAMES):
        raise ContractError(f'command must name {list(COMMAND_NAMES)} with one effort each, got '
                            f'{len(m.name)} names and {len(m.effort)} efforts')
    e = _finite(m.effort.tolist(), COMMAND_NAMES, 'torque command {} = {} is not finite')
    return stamp_ns(m.header.stamp), e[:4], e[4:]


def read_motor_joint(m: JointState, joint: str) -> float:
    """The step-mean torque of one motor's joint_state."""
    if m.name != [joint] or len(m.effort) != 1:
        raise ContractError(f'expected joint {joint!r} with one effort, got {list(m.name)[:3]} and '
                            f'{len(m.effort)} efforts')
    return _finite([m.effort[0]], (joint,), '{} effort = {} is not finite')[0]


def joint_states(ns: int, angle_rad, speed_radps, torque_nm, msg: JointState | None = None) -> JointState:
    if msg is None:
        msg = JointState()
        msg.name = list(WHEEL_JOINTS)
    set_stamp(msg.header, ns)
    msg.position = array('d', angle_rad)
    msg.velocity = array('d', speed_radps)
    msg.effort = array('d', torque_nm)
    return msg


def read_wheel_speeds(m: JointState) -> float:
    """Mean wheel speed (rad/s) of a joint_states message of the four wheel joints."""
    return 0.25 * sum(read_wheel_velocities(m))


def read_wheel_velocities(m: JointState) -> list[float]:
    """The four wheel speeds (rad/s) of a joint_states message, checked."""
    if len(m.velocity) != len(WHEEL_JOINTS) or m.name != list(WHEEL_JOINTS):
        raise ContractError(f'joint_states must name {list(WHEEL_JOINTS)} with one velocity each, got '
                            f'{len(m.name)} names and {len(m.velocity)} velocities')
    return _finite(m.velocity.tolist(), WHEEL_JOINTS, '{} velocity = {} is not finite')


def odometry(ns: int, distance_m: float, speed_mps: float, accel_mps2: float, grade: float,
             msg: Odometry | None = None) -> Odometry:
    """The car in the odom frame: x along the road, pitch from the grade (REP 103: uphill is
    negative pitch), forward speed in twist.linear.x."""
    m = msg
    if m is None:
        m = Odometry()
        m.header.frame_id = 'odom'
        m.child_frame_id = 'base_link'
    set_stamp(m.header, ns)
    m.pose.pose.position.x = float(distance_m)
    half = -0.5 * math.atan(grade)
    m.pose.pose.orientation.y = math.sin(half)
    m.pose.pose.orientation.w = math.cos(half)
    m.twist.twist.linear.x = float(speed_mps)
    return m


def read_odometry(m: Odometry) -> tuple[int, float, float]:
    """(stamp ns, distance m, speed m/s)."""
    return stamp_ns(m.header.stamp), m.pose.pose.position.x, m.twist.twist.linear.x


def motor_joint(ns: int, joint: str, angle_rad: float, speed_radps: float, torque_nm: float,
                msg: JointState | None = None) -> JointState:
    if msg is None:
        msg = JointState()
        msg.name = [joint]
    set_stamp(msg.header, ns)
    msg.position = array('d', (angle_rad,))
    msg.velocity = array('d', (speed_radps,))
    msg.effort = array('d', (torque_nm,))
    return msg


def battery_state(ns: int, voltage_v: float, current_a: float, soc: float, capacity_ah: float,
                  msg: BatteryState | None = None) -> BatteryState:
    m = msg if msg is not None else BatteryState()
    set_stamp(m.header, ns)
    m.voltage = float(voltage_v)
    m.current = float(-current_a)       # ROS convention: negative while discharging
    m.charge = float(soc * capacity_ah)
    m.capacity = float(capacity_ah)
    m.design_capacity = float(capacity_ah)
    m.percentage = float(soc)
    m.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING if current_a > 0 else BatteryState.POWER_SUPPLY_STATUS_CHARGING
    m.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
    m.present = True
    return m


def _flatten(prefix: str, obj, out: list[tuple[str, str]]):
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            _flatten(f'{prefix}.{k}' if prefix else str(k), v, out)
    elif isinstance(obj, float):
        out.append((prefix, repr(obj)))
    elif isinstance(obj, (list, tuple)):
        out.append((prefix, json.dumps(obj)))          # e.g. faults: a JSON array of objects
    else:
        out.append((prefix, str(obj)))


def summary_array(ns: int, name: str, summary: Mapping, final: bool) -> DiagnosticArray:
    """A summary dict as one DiagnosticStatus; nested keys flattened with dots, floats exact."""
    arr = DiagnosticArray()
    arr.header.stamp = time_msg(ns)
    st = DiagnosticStatus(level=DiagnosticStatus.OK, name=name,
                          message='final summary' if final else 'running summary', hardware_id='ev_drivetrain')
    kv: list[tuple[str, str]] = []
    _flatten('', summary, kv)
    st.values = [KeyValue(key=k, value=v) for k, v in kv]
    arr.status = [st]
    return arr


def read_motor_timeout(h: Header) -> tuple[int, int]:
    """(wheel index, step stamp ns) of a motors/timeouts or motors/answering event."""
    if h.frame_id not in WHEELS:
        raise ContractError(f'frame_id {h.frame_id!r} is not a wheel ({", ".join(WHEELS)})')
    return WHEELS.index(h.frame_id), stamp_ns(h.stamp)


def event(ns: int, what: str) -> Header:
    h = Header()
    h.stamp = time_msg(ns)
    h.frame_id = what
    return h
