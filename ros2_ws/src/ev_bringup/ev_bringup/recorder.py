"""bag_recorder: records the graph's topics into a rosbag2 bag (rosbags writer; mcap or sqlite3).

Raw CDR subscriptions (``raw=True``): the serialized bytes go to the bag as they came, with no
deserialise/serialise round trip. metadata.yaml (rosbag2 version 9, as Jazzy writes) carries for
every topic its type, the RIHS01 type_description_hash (from the publishers' endpoint info, which
equals the one rosbags computes from its Jazzy typestore) and the publishers' offered QoS
(``get_publishers_info_by_topic``).

Timestamps: every message of the graph begins with its sim-time stamp (``header.stamp``, or
``clock`` for rosgraph_msgs/Clock), so a message is stored at that sim time (like ``ros2 bag
record --use-sim-time``, but exact): the bag's duration is the run's sim time. A repeated lockstep
step (the player's re-send guard makes every node repeat its answer) is stored once per topic.

The node ends (``done_future``) after the cycle player's ``cycle/event`` 'cycle_end' once every
recorded step topic with a publisher has its last step and the final loss summary is in; or on
shutdown (Ctrl-C, SIGTERM). ``close()`` closes the bag and writes metadata.yaml.
"""
from __future__ import annotations

import importlib
import os
import struct
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rcl_interfaces.msg import ParameterDescriptor, ParameterType

from ev_msgs_py import contract as C

DIAGNOSTICS = 'diagnostics'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
# Every topic of the graph (relative names) and its type.
GRAPH_TOPICS = {**C.TOPIC_TYPES, DIAGNOSTICS: DIAGNOSTICS_TYPE}
# Topics with one message per lockstep step (reliable, keep-all); the rest are latched or periodic.
STEP_TOPICS = (C.CLOCK, C.REFERENCE, C.COMMAND, C.VCU_STATUS, C.JOINT_STATES, C.ODOM, C.BATTERY,
               *(C.motor_state_topic(w) for w in C.WHEELS), *(C.motor_joint_topic(w) for w in C.WHEELS))
# Step topics stamped t_k+1 (the plant's state after step k); the others carry t_k.
NEXT_STAMPED = (C.ODOM, C.JOINT_STATES, C.BATTERY)
LATCHED = (C.SUMMARY, C.CYCLE_EVENT)
STORAGES = ('mcap', 'sqlite3')
# Late joiners still get the last latched sample; keep-all so a burst is not cut to one.
LATCHED_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
END_GRACE_S = 10.0


def default_topics() -> list[str]:
    return list(GRAPH_TOPICS)


def check_topics(topics) -> list[str]:
    out = []
    for t in topics:
        rel = t.strip().lstrip('/')
        if rel not in GRAPH_TOPICS:
            raise ValueError(f'unknown topic {t!r}: the recorder knows the graph topics '
                             f'{", ".join(GRAPH_TOPICS)}')
        if rel not in out:
            out.append(rel)
    if not out:
        raise ValueError('no topics to record')
    return out


def check_storage(storage: str) -> str:
    if storage not in STORAGES:
        raise ValueError(f'unknown bag storage {storage!r}: expected one of {", ".join(STORAGES)}')
    return storage


def message_class(type_name: str):
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def stamp_of(data: bytes) -> int:
    """Sim-time stamp (ns) of a graph message from its CDR bytes: every type of the graph begins
    with a builtin_interfaces/Time (int32 sec, uint32 nanosec) right after the 4-byte
    encapsulation header (byte 1: 0 big-endian, 1 little-endian)."""
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nsec


def _qos_to_rosbags(q):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(d):
        ns = d.nanoseconds
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)
    return Qos(history=QosHistory(int(q.history)), depth=int(q.depth),
               reliability=QosReliability(int(q.reliability)), durability=QosDurability(int(q.durability)),
               deadline=t(q.deadline), lifespan=t(q.lifespan), liveliness=QosLiveliness(int(q.liveliness)),
               liveliness_lease_duration=t(q.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


class BagRecorder(Node):
    """Parameters: ``bag_dir`` (must not exist), ``storage`` (mcap | sqlite3), ``topics`` (relative
    graph topics; default all), ``stop_at_cycle_end`` (default true)."""

    def __init__(self, node_name: str = 'bag_recorder', **kwargs):
        super().__init__(node_name, **kwargs)
        ro = dict(read_only=True)
        self.bag_dir = self.declare_parameter('bag_dir', '', ParameterDescriptor(
            description='bag directory to create (must not exist)', **ro)).value
        storage = self.declare_parameter('storage', 'mcap', ParameterDescriptor(
            description='rosbag2 storage: mcap (Jazzy default) or sqlite3', **ro)).value
        topics = self.declare_parameter('topics', default_topics(), ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, description='graph topics to record (relative names)', **ro)).value
        self.stop_at_end = self.declare_parameter('stop_at_cycle_end', True, ParameterDescriptor(
            description='end after the cycle_end event once every step is in', **ro)).value
        if not self.bag_dir:
            raise ValueError("parameter 'bag_dir' is required (the bag directory to create)")
        self.storage = check_storage(storage)
        self.topics = check_topics(topics)
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        path = os.path.abspath(self.bag_dir)
        if os.path.exists(path):
            raise OSError(f'{path}: the bag directory exists already (rosbag2 bags are never overwritten)')
        os.makedirs(os.path.dirname(path), exist_ok=True)
        self.writer = Writer(path, version=Writer.VERSION_LATEST,
                             storage_plugin=StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3)
        self.writer.open()
        self.path = path
        self.resolved = {t: self.resolve_topic_name(t) for t in self.topics}
        self.conns: dict[str, object] = {}
        self.last_ns: dict[str, int] = {}
        self.counts = dict.fromkeys(self.topics, 0)
        self.published: set[str] = set()        # topics seen with a publisher
        self.step_ns: set[int] = set()           # distinct step stamps (for the step length)
        self.end_ns: int | None = None
        self.end_wall = None
        self.final_summary = False
        self.done_future = Future()
        self.closed = False
        # A topic is subscribed once its publisher is discovered (as ros2 bag record does). The
        # cycle player waits for the step-topic subscriptions before step 0, so by then this node
        # knows every step publisher and no step message is lost. The latched topics (the loss
        # summary, the cycle event) are subscribed at once with the contract's QoS, so that the
        # end of a short run is seen even if the graph is gone before its discovery.
        self.unsubscribed = [t for t in self.topics if t not in LATCHED]
        for t in self.topics:
            if t in LATCHED:
                self.subscribe(t)
        self.discover()
        self.discovery_timer = self.create_timer(0.05, self.discover)
        if C.CYCLE_EVENT not in self.topics and self.stop_at_end:   # the end is still needed
            from std_msgs.msg import Header
            self.create_subscription(Header, C.CYCLE_EVENT, lambda m: self.on_event(m.frame_id, m.stamp), LATCHED_SUB_QOS)
        self.timer = self.create_timer(0.2, self.check_end)
        self.get_logger().info(f'recording {len(self.topics)} topics to {path} ({storage})')

    def subscribe(self, t: str):
        """Step topics: reliable keep-all (contract.STEP_QOS). Others: keep-all, reliable and
        transient-local only if every publisher offers it (rosbag2's adaptive QoS)."""
        if t == C.CLOCK:        # volatile like every /clock; reliable keep-all so no step is missed
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        elif t in STEP_TOPICS:
            qos = C.STEP_QOS
        elif t in LATCHED:
            qos = LATCHED_SUB_QOS
        else:
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(self.resolved[t])]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self.create_subscription(message_class(GRAPH_TOPICS[t]), t, lambda data, t=t: self.on_message(t, data),
                                 qos, raw=True)

    def discover(self):
        for t in list(self.unsubscribed):
            if self.count_publishers(self.resolved[t]) > 0:
                self.unsubscribed.remove(t)
                self.subscribe(t)
        if not self.unsubscribed:
            if hasattr(self, "discovery_timer"):
                self.discovery_timer.cancel()

    # --- writing ------------------------------------------------------------------------------
    def connection(self, topic: str):
        conn = self.conns.get(topic)
        if conn is None:
            typ = GRAPH_TOPICS[topic]
            infos = self.get_publishers_info_by_topic(self.resolved[topic])
            qos = [_qos_to_rosbags(i.qos_profile) for i in infos]
            hashes = {str(i.topic_type_hash) for i in infos if str(i.topic_type_hash).startswith('RIHS01_')}
            rihs01 = hashes.pop() if len(hashes) == 1 else self.typestore.hash_rihs01(typ)
            msgdef, _ = self.typestore.generate_msgdef(typ, ros_version=2)
            conn = self.writer.add_connection(self.resolved[topic], typ, msgdef=msgdef, rihs01=rihs01,
                                              offered_qos_profiles=qos)
            self.conns[topic] = conn
        return conn

    def on_message(self, topic: str, data: bytes):
        if self.closed:
            return
        ns = stamp_of(data)
        if topic in STEP_TOPICS:
            if topic in self.last_ns and ns <= self.last_ns[topic]:
                return                               # a repeated step: stored once
            if len(self.step_ns) < 3:
                self.step_ns.add(ns)
        self.last_ns[topic] = ns
        self.writer.write(self.connection(topic), ns, data)
        self.counts[topic] += 1
        if topic == C.CYCLE_EVENT:
            from rclpy.serialization import deserialize_message
            from std_msgs.msg import Header
            h = deserialize_message(data, Header)
            self.on_event(h.frame_id, h.stamp)
        elif topic == C.SUMMARY and not self.final_summary:
            self._check_final(data)
        if self.end_ns is not None:
            self.check_end()

    def _check_final(self, data: bytes):
        """Is this loss summary the accountant's final one? (deserialised copy, 1 Hz sim time)"""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        arr = deserialize_message(data, DiagnosticArray)
        if any(s.message == 'final summary' for s in arr.status):
            self.final_summary = True

    def on_event(self, what: str, stamp):
        if what == 'cycle_end' and self.end_ns is None:
            self.end_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            self.end_wall = time.monotonic()

    # --- the end ------------------------------------------------------------------------------
    def pending(self) -> list[str]:
        """Recorded topics (with a publisher) whose last step has not arrived yet."""
        if self.end_ns is None:
            return ['cycle_end']
        for t in self.topics:
            if t not in self.published and self.count_publishers(self.resolved[t]) > 0:
                self.published.add(t)
        stamps = sorted(self.step_ns)
        dt = min((b - a for a, b in zip(stamps, stamps[1:])), default=0)
        out = []
        for t in self.topics:
            if t not in self.published and not self.counts[t]:
                continue
            if t in STEP_TOPICS:
                want = self.end_ns if t in NEXT_STAMPED else self.end_ns - dt
                if not dt or self.last_ns.get(t, -1) < want:
                    out.append(t)
            elif t == C.SUMMARY and not self.final_summary:
                out.append(t)
        return out

    def check_end(self):
        if not self.stop_at_end or self.done_future.done() or self.end_ns is None:
            return
        miss = self.pending()
        if miss and time.monotonic() - self.end_wall < END_GRACE_S:
            return
        if miss:
            self.get_logger().warn(f'cycle ended but {", ".join(miss)} did not complete within {END_GRACE_S:g} s')
        self.get_logger().info(f'cycle end: {sum(self.counts.values())} messages recorded')
        self.done_future.set_result(dict(self.counts))

    def close(self):
        """Close the bag (writes the storage index and metadata.yaml). Idempotent."""
        if self.closed:
            return
        self.closed = True
        self.writer.close()


def main(args=None):
    from ev_msgs_py.node_main import run_node
    return run_node(BagRecorder, args)


if __name__ == '__main__':
    raise SystemExit(main())
