"""Reading the graph's rosbag2 bags (rosbags, no rclpy): open a bag with a clear error, find a
graph topic whatever namespace it was recorded in, and the recorded speed reference as a Cycle.

``bag:DIR`` is the cycle name of a recorded reference: the cycle player replays it exactly (the
recorded speeds are already speed-scaled, so the scale defaults to 1, and the step is the
recorded one).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import contract as C

BAG_PREFIX = 'bag:'


class BagError(ValueError):
    """A bag that cannot be read or does not hold what is asked for; the message names the path."""


def is_bag_cycle(name: str) -> bool:
    return isinstance(name, str) and name.startswith(BAG_PREFIX)


def bag_path(name: str) -> Path:
    return Path(name[len(BAG_PREFIX):] if is_bag_cycle(name) else name)


@contextmanager
def open_bag(path):
    """An open rosbags AnyReader of the rosbag2 bag directory ``path`` (errors name the path)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such bag directory')
    if not p.is_dir() or not (p / 'metadata.yaml').is_file():
        raise BagError(f'{p}: not a rosbag2 bag directory (no metadata.yaml; an interrupted recording '
                       f'that was never closed has none)')
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as exc:         # rosbags raises its own error types for every defect
        raise BagError(f'{p}: cannot open the bag: {exc}') from None
    try:
        yield reader
    finally:
        reader.close()


def find_connections(reader, topic: str, path) -> list:
    """The connections of graph topic ``topic`` (relative name) in one namespace of the bag."""
    rel = topic.strip('/')
    found = [c for c in reader.connections if c.topic.strip('/') == rel or c.topic.endswith('/' + rel)]
    namespaces = {c.topic[:len(c.topic) - len(rel)].rstrip('/') for c in found}
    if len(namespaces) > 1:
        raise BagError(f'{path}: topic {rel!r} recorded in several namespaces ({sorted(namespaces)})')
    return found


@dataclass(frozen=True)
class RecordedReference:
    cycle: object           # ev_core.cycles.Cycle
    dt_s: float
    steps: int
    topic: str


def recorded_reference(name_or_path) -> RecordedReference:
    """The speed reference of a recorded run (topic ``reference``) as an ev_core Cycle with one
    point per recorded step plus the last step's target: resampling it at the recorded ``dt_s``
    gives back exactly the speeds, grades and step count the recorded run played (first loop only
    when the run looped)."""
    from ev_core.cycles import Cycle
    path = bag_path(name_or_path)
    with open_bag(path) as reader:
        conns = find_connections(reader, C.REFERENCE, path)
        if not conns:
            raise BagError(f'{path}: no {C.REFERENCE!r} topic in the bag '
                           f'(topics: {sorted({c.topic for c in reader.connections})})')
        rows: dict[int, tuple] = {}
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if list(msg.name) != list(C.REFERENCE_FIELDS) or len(msg.position) != len(C.REFERENCE_FIELDS):
                raise BagError(f'{path}: {conn.topic} message is not a speed reference '
                               f'(labels {list(msg.name)[:3]}...)')
            vals = dict(zip(C.REFERENCE_FIELDS, (float(x) for x in msg.position)))
            if vals['loop_index'] != 0:
                continue
            rows.setdefault(int(vals['step_index']), tuple(vals[k] for k in
                            ('speed_reference_mps', 'speed_target_next_mps', 'step_s', 'grade')))
        topic = conns[0].topic
    if not rows:
        raise BagError(f'{path}: the {topic} topic has no messages')
    n = len(rows)
    if sorted(rows) != list(range(n)):
        missing = sorted(set(range(max(rows) + 1)) - set(rows))[:5]
        raise BagError(f'{path}: the recorded reference misses steps {missing} (an incomplete recording)')
    ref = [rows[k] for k in range(n)]
    dts = {r[2] for r in ref}
    if len(dts) != 1:
        raise BagError(f'{path}: the recorded reference changes its step ({sorted(dts)[:3]} s)')
    dt = dts.pop()
    speed = np.array([r[0] for r in ref] + [ref[-1][1]])
    grade = np.array([r[3] for r in ref] + [ref[-1][3]])
    time_s = dt * np.arange(n + 1)      # as Cycle.resampled builds it: resampling is then exact
    return RecordedReference(Cycle(f'bag:{path}', time_s, speed, grade), dt, n, topic)
