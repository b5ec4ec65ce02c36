"""Intra-process delivery for nodes composed in one process (what rclcpp's
``use_intra_process_comms`` does; rclpy has none).

Composed mode (``ev run``, the default) runs all nodes of the graph in one process. Through DDS
every message would be serialised, written, taken and deserialised again in the same process:
about 20 us a delivery, 30 deliveries a step. With intra-process delivery on (one
``IntraProcess`` per rclpy context, switched on by whoever composes the nodes):

- a subscription made with :func:`subscription` gets the messages of the in-process publishers
  of its topic as the very message objects that were published, in publish order (one FIFO queue
  for the whole process, drained by executor tasks in bounded slices, so timers, services and
  signals are served between slices). The queue has no depth limit: nothing is dropped.
- a publisher made with :func:`publisher` also writes to DDS whenever a reader outside the bus
  is matched (ev echo, ev monitor, a recorder, ros2 topic echo, another stack), so every topic
  stays observable; with no such reader the DDS write is skipped (as rclcpp does), except for
  the first ``depth`` samples of a transient-local writer: the start of a run stays in the
  writer's history, so a recorder or viewer that matches shortly after the start still gets the
  run from its first step. A reader that joins later gets the samples written after it matched.
- the in-process subscriptions are not DDS endpoints: graph introspection (``ev topics -v``,
  ``ros2 topic info``) lists the graph's publishers and outside readers only, and the nodes do
  not hear in-process topics from outside publishers. ``ev run --no-intra-process`` (or
  --processes) gives full DDS endpoints for every node.

Without an ``IntraProcess`` for its context (``ros2 run``, ``ev node``, ``ev run --processes``,
tests that build nodes themselves) :func:`publisher` and :func:`subscription` are plain rclpy.

A published message object is queued as it is, not copied: a publisher may refill it only once
every subscriber has had it. The step nodes refill theirs for the next step, which only comes
after inputs that were queued behind the last one (FIFO); the cycle player refills only in
lockstep (a realtime tick can come before the queue has delivered the previous reference: a
refilled one made every node see step 2 twice and never step 1, and the graph stalled). A
subscriber must read what it needs in its callback (every node here does) and not keep the object.
"""
from __future__ import annotations

import time
from collections import deque
from itertools import repeat
from typing import Callable

_BUSES: dict[int, 'IntraProcess'] = {}       # id(rclpy context) -> its bus


class IntraPublisher:
    """A publisher's in-process half, wrapped around the rclpy publisher (the DDS half).

    Whether a DDS reader is matched is asked at each publish (0.7 us). A count kept from the
    writer's matched events was tried: in one test run it stayed 0 for two of four motor
    writers whose reader (ev monitor) was there before the graph started, so it is not used."""

    __slots__ = ('bus', 'dds', 'topic', 'callbacks', 'keep')

    def __init__(self, bus: 'IntraProcess', dds, topic: str, keep: int = 0):
        self.bus, self.dds, self.topic = bus, dds, topic
        self.callbacks = bus.subs.setdefault(topic, [])     # shared with later subscriptions
        self.keep = keep            # first samples written to DDS whoever listens (history)

    @property
    def outside(self) -> int:
        """DDS readers matched with this writer (readers outside the bus)."""
        return self.dds.get_subscription_count()

    def publish(self, msg) -> None:
        if self.keep:                   # the start of the run, in the writer's history
            self.keep -= 1
            self.dds.publish(msg)
        elif self.dds.get_subscription_count():     # a reader outside the bus
            self.dds.publish(msg)
        if self.callbacks:
            bus = self.bus
            bus.queue.extend(zip(self.callbacks, repeat(msg)))
            if not bus.scheduled:
                bus.scheduled = True
                bus.schedule(bus.drain)

    def get_subscription_count(self) -> int:
        """Matched readers: in-process subscriptions plus DDS readers."""
        return len(self.callbacks) + self.outside

    @property
    def topic_name(self) -> str:
        return self.topic

    def __getattr__(self, name):        # everything else (handle, qos_profile, ...) from rclpy's
        return getattr(self.dds, name)


class IntraSubscription:
    __slots__ = ('bus', 'topic', 'callback')

    def __init__(self, bus: 'IntraProcess', topic: str, callback: Callable):
        self.bus, self.topic, self.callback = bus, topic, callback
        bus.subs.setdefault(topic, []).append(callback)

    @property
    def topic_name(self) -> str:
        return self.topic


class IntraProcess:
    """The bus of one rclpy context. ``schedule(fn)`` must run ``fn`` later from the executor
    that spins the nodes (``EventsExecutor.create_task``)."""

    def __init__(self, schedule: Callable[[Callable], object], slice_s: float = 0.005):
        self.schedule = schedule
        self.slice_s = slice_s
        self.subs: dict[str, list[Callable]] = {}
        self.pubs: list[IntraPublisher] = []
        self.queue: deque = deque()
        self.scheduled = False
        self.delivered = 0

    def drain(self) -> None:
        """Deliver queued messages for up to ``slice_s``, then yield to the executor."""
        q = self.queue
        end = time.perf_counter() + self.slice_s
        n = 0
        try:
            while q:
                cb, msg = q.popleft()
                cb(msg)
                n += 1
                if not n & 15 and time.perf_counter() > end:
                    break
        finally:
            self.delivered += n
            if q:
                self.schedule(self.drain)
            else:
                self.scheduled = False



def enable(context, schedule: Callable[[Callable], object], **kwargs) -> IntraProcess:
    """Switch intra-process delivery on for the nodes of ``context`` created from now on."""
    bus = IntraProcess(schedule, **kwargs)
    _BUSES[id(context)] = bus
    return bus


def disable(context) -> None:
    _BUSES.pop(id(context), None)


def bus_of(node) -> IntraProcess | None:
    return _BUSES.get(id(node.context)) if _BUSES else None


def publisher(node, msg_type, topic: str, qos):
    """``node.create_publisher``, with in-process delivery when the node's context has a bus."""
    bus = bus_of(node)
    if bus is None:
        return node.create_publisher(msg_type, topic, qos)
    from rclpy.qos import DurabilityPolicy, HistoryPolicy
    latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.history == HistoryPolicy.KEEP_LAST
    p = IntraPublisher(bus, node.create_publisher(msg_type, topic, qos), node.resolve_topic_name(topic),
                       keep=qos.depth if latched else 0)
    bus.pubs.append(p)
    return p


def subscription(node, msg_type, topic: str, callback: Callable, qos):
    """``node.create_subscription``; in-process only when the node's context has a bus."""
    bus = bus_of(node)
    if bus is None:
        return node.create_subscription(msg_type, topic, callback, qos)
    return IntraSubscription(bus, node.resolve_topic_name(topic), callback)


def subscriber_count(node, topic: str) -> int:
    """Readers of ``topic`` (relative to ``node``): with a bus, its in-process subscriptions plus
    the DDS readers matched by an in-process publisher of the topic (or, if there is none, the
    DDS graph's count); without, the DDS graph's count."""
    name = node.resolve_topic_name(topic)
    bus = bus_of(node)
    if bus is None:
        return node.count_subscribers(name)
    pubs = [p for p in bus.pubs if p.topic == name]
    dds = pubs[0].outside if pubs else node.count_subscribers(name)
    return len(bus.subs.get(name, ())) + dds
