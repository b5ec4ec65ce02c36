"""Intra-process delivery (ev_msgs_py.intra) on a real rclpy context: in order and complete with no
depth limit, served in slices (timers run in between), DDS writes to outside readers only when
one is matched, and plain rclpy where no bus is enabled."""
import time

import pytest

N = 20000


@pytest.fixture
def bus_ctx(domains):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from ev_msgs_py import intra
    domains.set(domains.next_id())
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    bus = intra.enable(ctx, ex.create_task, slice_s=0.002)
    nodes = []

    def node(name):
        n = rclpy.create_node(name, context=ctx)
        ex.add_node(n)
        nodes.append(n)
        return n
    yield ctx, ex, bus, node
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()
    intra.disable(ctx)
    rclpy.shutdown(context=ctx)


def header(k):
    from std_msgs.msg import Header
    h = Header()
    h.stamp.sec, h.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
    h.frame_id = str(k)
    return h


def spin_until(ex, cond, timeout_s=60.0):
    from rclpy.task import Future
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        ex.spin_until_future_complete(Future(), timeout_sec=0.05)
    return cond()


def test_every_message_arrives_in_order_and_timers_run_between_slices(bus_ctx):
    from std_msgs.msg import Header
    from ev_msgs_py import contract as C
    from ev_msgs_py import intra
    _, ex, bus, node = bus_ctx
    a, b = node('talker'), node('listener')
    pub = intra.publisher(a, Header, 'chain', C.STEP_QOS)
    got, ticks, ticks_while_busy = [], [], []

    def on_msg(m):                       # a chain, as in the lockstep graph: each message sends the next
        k = int(m.frame_id)
        got.append(k)
        busy = sum(1 for _ in range(300))    # some work per message
        assert busy == 300
        if k + 1 < N:
            pub.publish(header(k + 1))
    intra.subscription(b, Header, 'chain', on_msg, C.STEP_QOS)

    def tick():
        ticks.append(len(got))
        if 0 < len(got) < N:
            ticks_while_busy.append(len(got))
    b.create_timer(0.001, tick)
    pub.publish(header(0))
    assert spin_until(ex, lambda: len(got) == N)
    assert got == list(range(N))
    assert bus.delivered == N and not bus.queue
    assert ticks_while_busy, 'the timer never ran while the chain was being delivered'


def test_a_burst_beyond_any_qos_depth_is_not_dropped(bus_ctx):
    from std_msgs.msg import Header
    from ev_msgs_py import contract as C
    from ev_msgs_py import intra
    _, ex, bus, node = bus_ctx
    a = node('burst')
    pub = intra.publisher(a, Header, 'burst', C.STEP_QOS)
    got = {0: [], 1: []}
    for i in (0, 1):
        intra.subscription(node(f'reader{i}'), Header, 'burst', lambda m, i=i: got[i].append(int(m.frame_id)),
                           C.STEP_QOS)
    for k in range(10 * C.STEP_HISTORY):
        pub.publish(header(k))           # 10 x the history depth, all queued before any delivery
    assert len(bus.queue) == 2 * 10 * C.STEP_HISTORY
    assert spin_until(ex, lambda: not bus.queue)
    assert got[0] == got[1] == list(range(10 * C.STEP_HISTORY))


def test_dds_write_only_when_an_outside_reader_is_matched(bus_ctx):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Header
    from ev_msgs_py import contract as C
    from ev_msgs_py import intra
    _, ex, bus, node = bus_ctx
    a, b = node('writer'), node('inner')
    pub = intra.publisher(a, Header, 'observed', C.STEP_QOS)
    inner = []
    intra.subscription(b, Header, 'observed', lambda m: inner.append(int(m.frame_id)), C.STEP_QOS)
    assert intra.subscriber_count(a, 'observed') == 1        # in-process only: no DDS endpoint
    assert a.count_subscribers('/observed') == 0
    depth = C.STEP_QOS.depth
    for k in range(depth + 50):          # nobody outside: the first `depth` go to the DDS history only
        pub.publish(header(k))
    assert pub.keep == 0
    assert spin_until(ex, lambda: len(inner) == depth + 50)

    ctx2 = rclpy.Context()                                   # an outside reader (ev echo, a recorder)
    rclpy.init(context=ctx2)
    ex2 = EventsExecutor(context=ctx2)
    outer_node = rclpy.create_node('outside', context=ctx2)
    ex2.add_node(outer_node)
    outer = []
    outer_node.create_subscription(Header, 'observed', lambda m: outer.append(int(m.frame_id)), C.STEP_QOS)
    try:
        assert spin_until(ex, lambda: pub.outside == 1)
        assert pub.get_subscription_count() == 2 and intra.subscriber_count(a, 'observed') == 2
        # transient local: the late reader gets the start of the run from the writer's history
        assert spin_until(ex2, lambda: len(outer) == depth), len(outer)
        assert outer == list(range(depth))
        for k in range(depth + 50, depth + 150):
            pub.publish(header(k))
        assert spin_until(ex, lambda: len(inner) == depth + 150)
        ok = spin_until(ex2, lambda: len(outer) == depth + 100)
        assert ok, (len(outer), outer[:3], outer[-3:])
        # then every sample written after it matched; the 50 written while nobody listened after
        # the first `depth` were never written to DDS
        assert outer == list(range(depth)) + list(range(depth + 50, depth + 150))
        assert inner == list(range(depth + 150))
    finally:
        ex2.remove_node(outer_node)
        outer_node.destroy_node()
        ex2.shutdown()
        rclpy.shutdown(context=ctx2)


@pytest.fixture
def plain_node(domains):
    """A node in a context of its own, without a bus."""
    import rclpy
    domains.set(domains.next_id())
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    n = rclpy.create_node('plain', context=ctx)
    yield n
    n.destroy_node()
    rclpy.shutdown(context=ctx)


def test_without_a_bus_it_is_plain_rclpy(plain_node):
    from rclpy.publisher import Publisher
    from rclpy.subscription import Subscription
    from std_msgs.msg import Header
    from ev_msgs_py import contract as C
    from ev_msgs_py import intra
    n = plain_node
    assert intra.bus_of(n) is None
    assert isinstance(intra.publisher(n, Header, 'x', C.STEP_QOS), Publisher)
    assert isinstance(intra.subscription(n, Header, 'x', lambda m: None, C.STEP_QOS), Subscription)
    assert intra.subscriber_count(n, 'x') == n.count_subscribers('/x')


class CountingPublisher:
    def __init__(self, readers):
        self.readers, self.sent = readers, []

    def get_subscription_count(self):
        return self.readers

    def publish(self, msg):
        self.sent.append((msg.status[0].level, msg.status[0].message, [(kv.key, kv.value) for kv in msg.status[0].values]))


def test_diagnostics_are_built_only_for_a_matched_reader(plain_node):
    from ev_msgs_py.diagnostics import WARN, Diagnostics
    n = plain_node
    d = Diagnostics(n, stale_after_s=0)
    d.pub = CountingPublisher(0)
    made = []

    def values():
        made.append(1)
        return {'x': 1.0}
    d.warn('limit', 'a limit binds')
    for k in range(25):                       # 2.5 s sim: periods at 0, 1 and 2 s
        d.step(k * 100_000_000, values)
    assert d.pub.sent == [] and made == []    # nobody listens: no status built
    assert d.flags == {} and d.counts == {'limit': 1}
    d.pub.readers = 1
    d.warn('limit', 'a limit binds again')
    for k in range(25, 35):                   # the period at 3 s
        d.step(k * 100_000_000, values)
    assert len(d.pub.sent) == 1 and made == [1]
    level, text, kvs = d.pub.sent[0]
    assert level == WARN and text == 'a limit binds again'
    assert ('x', '1') in kvs and ('count: limit', '2') in kvs
