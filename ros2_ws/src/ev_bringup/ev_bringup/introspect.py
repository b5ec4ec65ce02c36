"""Graph introspection shared by ``ev topics``, ``ev echo`` and ``ev monitor``: a short-lived probe
node in its own rclpy Context, bounded graph discovery, QoS matched to the publishers (as
``ros2 topic echo`` chooses it), messages as plain dicts / YAML (what rosidl_runtime_py's
message_to_ordereddict / message_to_yaml give; that package is not in the PyPI wheels), sub-field
selection, and sampling subscriptions that never hold a lockstep graph back.

rclpy is imported lazily (inside functions) so that importing this module stays cheap.
"""
from __future__ import annotations

import array
import importlib
import os
import re
import sys
import time
from collections import OrderedDict

# topics every ROS node has; not part of the ev graph
INFRA_TOPICS = ('/parameter_events', '/rosout')


class IntrospectError(LookupError):
    """A topic that is not there, a type that cannot be imported, a bad field path."""


# ---------------------------------------------------------------------------------- names
def normalise_namespace(ns: str | None) -> str:
    """'' or '/' -> ''; 'car_a' or '/car_a/' -> '/car_a'."""
    ns = (ns or '').strip().strip('/')
    return f'/{ns}' if ns else ''


def resolve_topic(topic: str, namespace: str | None = '') -> str:
    """A topic name as the graph's nodes in ``namespace`` resolve it (relative -> under the
    namespace, absolute unchanged)."""
    topic = topic.strip()
    if not topic:
        raise IntrospectError('empty topic name')
    if topic.startswith('/'):
        return '/' + topic.strip('/')
    return f'{normalise_namespace(namespace)}/{topic.strip("/")}'


def in_namespace(topic: str, namespace: str | None) -> bool:
    ns = normalise_namespace(namespace)
    return not ns or topic.startswith(ns + '/')


# ---------------------------------------------------------------------------------- probe node
class Probe:
    """A short-lived rclpy node in its own Context (domain from ROS_DOMAIN_ID), for discovery and
    sampling. Use as a context manager. rclpy's signal handlers are not installed, so Ctrl-C is a
    plain KeyboardInterrupt that the verb turns into a clean exit."""

    def __init__(self, name: str, loopback: bool = True, domain_id: int | None = None):
        if loopback:
            from .graph import LOOPBACK_ENV
            os.environ.update(LOOPBACK_ENV)
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        if self.node is not None:
            if self.executor is not None:
                self.executor.shutdown(timeout_sec=0.5)
                self.executor = None
            self.node.destroy_node()
            self.node = None
            if self.context.ok():
                self._rclpy.shutdown(context=self.context)

    # ----- discovery
    def topics(self, include_infra: bool = True) -> dict[str, list[str]]:
        out = {}
        for name, types in self.node.get_topic_names_and_types():
            if include_infra or name not in INFRA_TOPICS:
                out[name] = list(types)
        return out

    def discover(self, wait_s: float, namespace: str = '', settle_s: float = 0.5,
                 need: set[str] | None = None, poll_s: float = 0.05) -> dict[str, list[str]]:
        """Topics (name -> types) of the graph, polled until the set is unchanged for ``settle_s``
        (with at least one graph topic, and every topic of ``need`` present if given) or until
        ``wait_s`` has passed; whatever was found by then."""
        start = time.monotonic()
        end = start + max(0.0, wait_s)
        last, since = None, time.monotonic()
        while True:
            found = {t: ty for t, ty in self.topics().items() if in_namespace(t, namespace) or t in INFRA_TOPICS}
            now = time.monotonic()
            if found != last:
                last, since = found, now
            graph = [t for t in found if t not in INFRA_TOPICS]
            complete = need is None or need <= set(found)
            if graph and complete and now - since >= settle_s:
                return found
            if need is not None and complete and graph:
                return found
            if now >= end:
                return found
            time.sleep(poll_s)     # discovery poll (bounded by wait_s)

    def topic_type(self, topic: str, wait_s: float) -> str:
        """The type of ``topic`` (fully qualified) once discovered; IntrospectError after ``wait_s``."""
        end = time.monotonic() + max(0.0, wait_s)
        while True:
            types = dict(self.node.get_topic_names_and_types()).get(topic)
            if types:
                if len(types) > 1:
                    raise IntrospectError(f'{topic} has more than one type: {", ".join(types)}')
                return types[0]
            if time.monotonic() >= end:
                raise IntrospectError(f'topic {topic} not found in the graph within {wait_s:g} s '
                                      f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})')
            time.sleep(0.05)     # discovery poll (bounded by wait_s)

    def publisher_qos(self, topic: str):
        return [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]

    def subscribe(self, topic: str, msg_class, qos, callback=None):
        return self.node.create_subscription(msg_class, topic, callback or (lambda _m: None), qos)

    def spin_once(self, timeout_s: float):
        if self.executor is None:
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        self.executor.spin_once(timeout_sec=timeout_s)


# ---------------------------------------------------------------------------------- types and QoS
def message_class(type_name: str):
    """'sensor_msgs/msg/JointState' (or 'sensor_msgs/JointState') -> the Python message class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise IntrospectError(f'not a message type name: {type_name!r}')
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError):
        raise IntrospectError(f'message type {type_name} is not installed in this environment') from None


def matching_qos(publisher_qos, depth: int = 10, reliability: str = 'auto', durability: str = 'auto'):
    """A subscription QoS compatible with every publisher, chosen as ros2 topic echo chooses it:
    reliable if all publishers are reliable, transient local if all are (a late joiner then gets
    what the writers keep: the last message of a latched topic). ``reliability`` ('reliable',
    'best_effort') and ``durability`` ('volatile', 'transient_local') override 'auto'. Keep-last
    ``depth``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    pubs = list(publisher_qos)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    if reliability == 'auto':
        if pubs and not all(p.reliability == ReliabilityPolicy.RELIABLE for p in pubs):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
    else:
        qos.reliability = {'reliable': ReliabilityPolicy.RELIABLE,
                           'best_effort': ReliabilityPolicy.BEST_EFFORT}[reliability]
    if durability == 'auto':
        if pubs and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs):
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        qos.durability = {'volatile': DurabilityPolicy.VOLATILE,
                          'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}[durability]
    return qos


def contract_durability(topic: str) -> str:
    """'auto' (match the publishers) or 'volatile' for ``topic`` (any namespace). The graph's step
    topics keep a transient-local history for late-matched graph nodes; a viewer wants the live
    stream, not that history, so they are read volatile. The latched topics (loss/summary,
    cycle/event) and topics outside the contract follow the publishers."""
    from ev_msgs_py import contract as C
    latched = {C.SUMMARY, C.CYCLE_EVENT}
    for rel in C.TOPIC_TYPES:
        if rel not in latched and (topic == '/' + rel or topic.endswith('/' + rel)):
            return 'volatile'
    return 'auto'


def sampling_qos(depth: int = 1):
    """What the monitor samples step topics with: best effort, volatile, keep-last ``depth``.
    Compatible with any publisher; the writer never waits for it nor resends to it, and it gets
    no history on matching, only the live stream."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


# ---------------------------------------------------------------------------------- messages
def is_message(obj) -> bool:
    return hasattr(type(obj), 'get_fields_and_field_types')


def to_plain(value):
    """A message (or field value) as OrderedDicts, lists and scalars, as rosidl_runtime_py's
    message_to_ordereddict gives it (bytes/octets as characters, arrays as lists)."""
    if is_message(value):
        return OrderedDict((f, to_plain(getattr(value, f))) for f in value.get_fields_and_field_types())
    if isinstance(value, (bytes, bytearray)):
        return ''.join(chr(c) for c in value)
    if isinstance(value, array.array):
        return value.tolist()
    if hasattr(value, 'tolist') and not isinstance(value, (int, float, bool, str)):   # numpy arrays/scalars
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    return value


def _yaml_dumper():
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def dict_repr(dumper, data):
        return dumper.represent_mapping('tag:yaml.org,2002:map', data.items())
    Dumper.add_representer(OrderedDict, dict_repr)
    return Dumper


_DUMPER = None


def to_yaml(value) -> str:
    """``value`` (message or plain) as block YAML, like rosidl_runtime_py's message_to_yaml."""
    global _DUMPER
    import yaml
    if _DUMPER is None:
        _DUMPER = _yaml_dumper()
    plain = to_plain(value)
    text = yaml.dump(plain, Dumper=_DUMPER, default_flow_style=False, allow_unicode=True, width=sys.maxsize,
                     sort_keys=False)
    if text.endswith('\n...\n'):       # a bare scalar document
        text = text[:-4]
    return text


def labelled_pairs(msg):
    """A labelled vector (JointState with one position per name, no velocity/effort) as
    OrderedDict label -> value, or None if ``msg`` is not one."""
    names, pos = getattr(msg, 'name', None), getattr(msg, 'position', None)
    if names is None or pos is None or not hasattr(msg, 'effort'):
        return None
    if len(names) == 0 or len(names) != len(pos) or len(msg.velocity) or len(msg.effort):
        return None
    return OrderedDict(zip(names, to_plain(pos)))


def labelled_view(msg) -> OrderedDict:
    """header + label: value pairs of a labelled vector (``ev echo --labelled``)."""
    pairs = labelled_pairs(msg)
    if pairs is None:
        raise IntrospectError(f'{type(msg).__name__} message is not a labelled vector '
                              '(a JointState with one position per name)')
    return OrderedDict([('header', to_plain(msg.header)), ('values', pairs)])


_STEP = re.compile(r'([^.\[\]]+)|\[(-?\d+)\]')


def select_field(msg, path: str):
    """``msg`` at ``path``: 'header.stamp', 'twist.twist.linear.x', 'position[2]', 'status[0].values';
    on a labelled vector a label selects its value ('torque_nm')."""
    value = msg
    pos = 0
    path = path.strip()
    steps = []
    while pos < len(path):
        if path[pos] == '.':
            pos += 1
            continue
        m = _STEP.match(path, pos)
        if not m:
            raise IntrospectError(f'bad field path {path!r}')
        steps.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not steps:
        raise IntrospectError('empty field path')
    done = []
    for step in steps:
        if isinstance(step, int):
            try:
                value = value[step]
            except (IndexError, TypeError, KeyError):
                raise IntrospectError(f"no index [{step}] in {'.'.join(map(str, done)) or 'message'}") from None
        elif is_message(value) and step in value.get_fields_and_field_types():
            value = getattr(value, step)
        else:
            pairs = labelled_pairs(value) if is_message(value) else None
            if pairs is not None and step in pairs:
                value = pairs[step]
            else:
                fields = list(value.get_fields_and_field_types()) if is_message(value) else []
                extra = f'; labels: {", ".join(pairs)}' if pairs else ''
                raise IntrospectError(f"no field '{step}' in {'.'.join(map(str, done)) or type(msg).__name__}"
                                      f" (fields: {', '.join(fields) or 'none'}{extra})")
        done.append(step)
    return value


def take_all(sub, limit: int = 1000) -> list:
    """Every message waiting in ``sub``'s reader history (oldest first), without an executor: the
    reader is keep-last, so what the monitor does not take is simply overwritten."""
    out = []
    with sub.handle:
        while len(out) < limit:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                break
            out.append(got[0])
    return out


def stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9
