"""Per-node diagnostics on ``diagnostics`` (diagnostic_msgs/DiagnosticArray, the ROS convention),
and the input checks every message handler goes through.

Each node owns one ``Diagnostics``: handlers flag conditions (WARN: a limit binding; ERROR: an
input rejected or stale) and the node calls ``step(sim_ns, values)`` once per step; once per
``period_s`` of sim time one DiagnosticStatus is published: the worst level flagged in the period,
the flagged texts as the message (``ok`` if none), the node's values and the cumulative counters.
A wall timer reports ERROR ``stale`` when no step arrived for ``stale_after_s`` wall seconds
while a cycle is running (not before the first step nor after ``cycle_end``).

``guard(handler, topic)`` wraps a subscription callback: a message that breaks the contract
(``ContractError``: wrong names or length, non-finite values, a stamp from the past or the far
future) is dropped with an ERROR on diagnostics and a throttled log line; the node carries on.
Any other exception is reported the same way with its type, never silently.
"""
from __future__ import annotations

import time
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from . import contract as C
from . import intra
from .convert import NS, ContractError, set_stamp

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', DiagnosticStatus.STALE: 'STALE'}
# /diagnostics as diagnostic_updater publishes it: reliable, keep last 10.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


class Diagnostics:
    def __init__(self, node, period_s: float = 1.0, stale_after_s: float = 5.0):
        self.node = node
        self.period_ns = int(round(period_s * NS))
        self.stale_after_s = stale_after_s
        self.pub = intra.publisher(node, DiagnosticArray, C.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.name = node.get_fully_qualified_name()
        self.flags: dict[str, tuple[bytes, str]] = {}     # this period: key -> (worst level, text)
        self.counts: dict[str, int] = {}                  # since start: key -> times flagged
        self.next_ns: int | None = None
        self.last_ns: int | None = None
        self.last_values: Mapping | Callable[[], Mapping] = {}   # the last step's values (or their maker)
        self.wall_last_step = None
        self.ended = False
        self._stale_reported = False
        self._arr = DiagnosticArray()
        self._st = DiagnosticStatus(name=self.name, hardware_id='ev_drivetrain')
        self._arr.status = [self._st]
        if stale_after_s > 0:
            node.create_timer(min(1.0, stale_after_s / 2), self._check_stale)
        node.create_subscription(Header, C.CYCLE_EVENT, self._on_event, C.LATCHED_QOS)

    # --- conditions ---------------------------------------------------------------------
    def flag(self, level: bytes, key: str, text: str) -> None:
        old = self.flags.get(key)
        if old is None or level > old[0]:
            self.flags[key] = (level, text)
        self.counts[key] = self.counts.get(key, 0) + 1

    def warn(self, key: str, text: str) -> None:
        self.flag(WARN, key, text)

    def error(self, key: str, text: str) -> None:
        self.flag(ERROR, key, text)

    def reject(self, topic: str, reason: str) -> None:
        self.error(f'rejected {topic}', f'rejected {topic}: {reason}')
        self.node.get_logger().warning(f'rejected a message on {topic}: {reason}', throttle_duration_sec=1.0)

    def guard(self, handler: Callable, topic: str) -> Callable:
        def callback(msg):
            try:
                handler(msg)
            except ContractError as exc:
                self.reject(topic, str(exc))
            except Exception as exc:                       # reported, never silent; the node carries on
                self.error('internal', f'{topic}: {type(exc).__name__}: {exc}')
                self.node.get_logger().error(f'handling a message on {topic}: {type(exc).__name__}: {exc}',
                                             throttle_duration_sec=1.0)
        return callback

    # --- publishing ---------------------------------------------------------------------
    def step(self, ns: int, values: Mapping | Callable[[], Mapping]) -> None:
        """Called once per step with the step's sim stamp; publishes once per period."""
        self.wall_last_step = time.monotonic()
        self._stale_reported = False
        self.last_ns = ns
        if self.next_ns is None:
            self.next_ns = ns
        if ns < self.next_ns:
            return
        while self.next_ns <= ns:
            self.next_ns += self.period_ns
        self.last_values = values
        if self.pub.get_subscription_count():
            self.publish(ns, values)
        else:                       # nobody listens: no status is built; the period still ends
            self.flags.clear()

    def publish(self, ns: int, values: Mapping | Callable[[], Mapping]) -> None:
        if callable(values):
            values = values()
        level = max((lv for lv, _ in self.flags.values()), default=OK)
        texts = [t for lv, t in sorted(self.flags.values(), key=lambda x: x[0], reverse=True)]
        st = self._st
        st.level = level
        st.message = '; '.join(texts)[:500] if texts else 'ok'
        st.values = ([KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
                     + [KeyValue(key=f'count: {k}', value=str(n)) for k, n in sorted(self.counts.items())])
        set_stamp(self._arr.header, ns)
        self.pub.publish(self._arr)
        self.flags.clear()

    def _check_stale(self) -> None:
        if self.ended or self.wall_last_step is None or self._stale_reported:
            return
        idle = time.monotonic() - self.wall_last_step
        if idle >= self.stale_after_s:
            self._stale_reported = True
            self.error('stale', f'stale: no input for {idle:.1f} s (wall) since sim time {self.last_ns / NS:.2f} s')
            self.publish(self.last_ns or 0, self.last_values)

    def _on_event(self, msg: Header) -> None:
        if msg.frame_id == 'cycle_end':
            self.ended = True


class StepWindow:
    """Which stamps a node accepts: not older than its current step (stale or duplicate), not
    more than ``ahead_steps`` steps beyond it (from the future: this bounds what a node buffers).
    In realtime mode a graph that falls behind the player's clock buffers the steps it has yet
    to do, so the window is as deep as the topics' history (contract.STEP_HISTORY). Before the
    first step any stamp is accepted."""

    def __init__(self, ahead_steps: int = C.STEP_HISTORY):
        self.ahead_steps = ahead_steps
        self.current_ns: int | None = None
        self.dt_ns: int | None = None

    def check(self, ns: int, what: str) -> None:
        cur = self.current_ns
        if cur is None:
            return
        if ns < cur:
            raise ContractError(f'{what} stamp {ns / NS:.3f} s is older than the current step {cur / NS:.3f} s')
        if self.dt_ns and ns > cur + self.ahead_steps * self.dt_ns:
            raise ContractError(f'{what} stamp {ns / NS:.3f} s is more than {self.ahead_steps} steps ahead of '
                                f'the current step {cur / NS:.3f} s')

    def advance(self, ns: int, dt_ns: int | None = None) -> None:
        self.current_ns = ns
        if dt_ns:
            self.dt_ns = dt_ns
