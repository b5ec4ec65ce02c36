"""The floor under `ev run --processes`: what one message between two rclpy processes costs on
this machine, with no simulation work at all.

Two processes (EventsExecutor each, the graph's step QoS, sensor_msgs/JointState of the size of a
motor state) play ping-pong for N round trips. Printed: the round trip (wall), and the CPU time
(user + system, both processes, all threads: DDS listener and event threads included) per
one-way delivery. The lockstep graph makes 30 such deliveries a step (15 publishes, see the README),
so 30 x the CPU per delivery / the number of cores estimates the step period of --processes
however little the nodes compute (an estimate: a busy pipeline amortises some wake-ups).

    .venv/bin/python bench/bench_ipc.py [N]
"""
from __future__ import annotations

import os
import resource
import subprocess
import sys
import time

os.environ.update(ROS_LOCALHOST_ONLY='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                  ROS_DOMAIN_ID=os.environ.get('BENCH_DOMAIN_ID', '198'))
os.environ.setdefault('AMENT_PREFIX_PATH', os.path.dirname(os.path.dirname(sys.executable)))

FIELDS = 22


def make_msg(k: int):
    from array import array
    from sensor_msgs.msg import JointState
    m = JointState()
    m.name = [f'field_{i}_w' for i in range(FIELDS)]
    m.position = array('d', [float(k)] * FIELDS)
    m.header.stamp.sec = k
    return m


def node(role: str, n: int) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from ev_msgs_py.contract import STEP_QOS
    rclpy.init()
    nd = rclpy.create_node(f'ipc_{role}')
    ex = EventsExecutor()
    ex.add_node(nd)
    out, inp = ('ping', 'pong') if role == 'ping' else ('pong', 'ping')
    pub = nd.create_publisher(JointState, out, STEP_QOS)
    done = Future()
    msg = make_msg(0)
    t = {}

    def on_msg(m):
        k = m.header.stamp.sec
        if role == 'pong':
            msg.header.stamp.sec = k
            pub.publish(msg)
            if k >= n:
                done.set_result(True)
            return
        if k >= n:
            t['end'] = time.perf_counter()
            done.set_result(True)
            return
        msg.header.stamp.sec = k + 1
        pub.publish(msg)
    nd.create_subscription(JointState, inp, on_msg, STEP_QOS)
    if role == 'ping':
        while pub.get_subscription_count() < 1 or nd.count_publishers('pong') < 1:
            ex.spin_once(timeout_sec=0.05)
        warm = time.monotonic() + 1.0             # let the pong side match our writer too
        while time.monotonic() < warm:
            ex.spin_once(timeout_sec=0.05)
        t['start'] = time.perf_counter()
        pub.publish(msg)
    while not done.done():
        ex.spin_until_future_complete(done, timeout_sec=0.25)
    if role == 'ping':
        print(f'{t["end"] - t["start"]:.6f}')
    nd.destroy_node()
    rclpy.shutdown()


def cpu_of(p: subprocess.Popen) -> float:
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return ru.ru_utime + ru.ru_stime


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5000
    runs = {}
    for count in (0, n):          # 0 round trips: start-up and shut-down CPU, subtracted
        pong = subprocess.Popen([sys.executable, __file__, '--role', 'pong', str(count)], stderr=subprocess.DEVNULL)
        ping = subprocess.Popen([sys.executable, __file__, '--role', 'ping', str(count)],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        wall = float(ping.stdout.read().strip() or 'nan')
        runs[count] = (wall, cpu_of(ping) + cpu_of(pong))
    wall, cpu = runs[n]
    cpu_net = cpu - runs[0][1]
    deliveries = 2 * n
    per = cpu_net / deliveries
    cores = os.cpu_count() or 1
    print(f'rclpy ping-pong between two processes ({FIELDS}-value JointState, reliable, transient local), '
          f'{n} round trips, {cores} cores:')
    print(f'  round trip {1e6 * wall / n:.0f} us wall; CPU {1e6 * per:.0f} us per one-way delivery '
          f'(both processes, all threads, start-up subtracted)')
    est = 30 * per / cores
    print(f'  at that cost, 30 deliveries a lockstep step would take {1e3 * est:.2f} ms/step of CPU over {cores} '
          f'cores ({0.1 / est:.0f}x at dt 0.1 s) with no simulation work; a busy pipeline amortises some '
          f'of the wake-ups (a publish to 6 readers, processes that are awake anyway), so this is an '
          f'estimate of the floor, not a bound')
    print(f'  100x at dt 0.1 s (1 ms a step on {cores} cores) leaves room for about '
          f'{cores * 1e-3 / per:.0f} such deliveries a step')
    return 0


if __name__ == '__main__':
    if len(sys.argv) > 2 and sys.argv[1] == '--role':
        node(sys.argv[2], int(sys.argv[3]))
        raise SystemExit(0)
    raise SystemExit(main())
