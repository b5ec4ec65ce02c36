"""cycle_player: owns simulated time; publishes clock and the stamped speed reference.

lockstep: step k+1 is published when the plant's joint_states for t_k+1 arrive, so the graph runs
as fast as it can and deterministically; the motors' loss reports and the battery of step k
complete while step k+1 is being commanded (every node orders its inputs by stamp). If a step does
not complete within ``step_timeout_s`` (wall) the reference is published again; nodes answer a
repeated stamp by repeating their output, so a slow start-up cannot lose a step.
realtime: steps follow the wall clock times ``realtime_factor``; period jitter and overruns are
measured and reported at the end. A graph that falls ``max_lead_steps`` (500) steps behind holds
the reference until it is half way back (real time slips; ``holds`` and ``held_s`` in the stats,
WARN on diagnostics): further behind it would reject stamps beyond its step window and lose steps off the
topics' history.
"""
from __future__ import annotations

import json
import time
from array import array

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.task import Future
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ev_core.closed_loop import reference_points
from ev_core.cycles import load_cycle
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py import intra
from ev_msgs_py.diagnostics import Diagnostics
from ev_msgs_py.node_main import run_node


def _float_desc(text, lo, hi):
    return ParameterDescriptor(description=text, read_only=True,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])


class CyclePlayer(Node):
    def __init__(self, node_name: str = 'cycle_player', **kwargs):
        super().__init__(node_name, **kwargs)
        ro = dict(read_only=True)
        cycle = self.declare_parameter('cycle', 'udds', ParameterDescriptor(
            description='udds, hwfet, nedc, a CSV path (time_s,speed_mps[,grade]), or bag:DIR (the '
            'reference of a recorded run: speed_scale defaults to 1, dt_s is the recorded step)', **ro)).value
        from ev_msgs_py.bag import is_bag_cycle, recorded_reference
        rec = recorded_reference(cycle) if is_bag_cycle(cycle) else None
        scale = self.declare_parameter('speed_scale', 1.0 if rec else 0.5, _float_desc('speed multiplier', 1e-3, 10.0)).value
        self.dt_s = self.declare_parameter('dt_s', rec.dt_s if rec else 0.1, _float_desc('control step (s)', 1e-4, 10.0)).value
        if rec and self.dt_s != rec.dt_s:
            raise ValueError(f"parameter 'dt_s': {cycle} was recorded with a {rec.dt_s:g} s step, "
                             f"got {self.dt_s:g} (leave dt_s unset to replay it)")
        self.extra_subscribers = list(self.declare_parameter('extra_subscribers', [''], ParameterDescriptor(
            description='topics that must each have one more subscriber before step 0 (a recorder); '
            'one entry per extra subscriber, empty entries ignored', **ro)).value)
        self.mode = self.declare_parameter('mode', 'lockstep', ParameterDescriptor(
            description='lockstep (as fast as the graph goes) or realtime', **ro)).value
        self.factor = self.declare_parameter('realtime_factor', 1.0, _float_desc('realtime speed-up', 1e-3, 1e4)).value
        self.loops = self.declare_parameter('loops', 1, ParameterDescriptor(
            description='times to play the cycle back to back', integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)], **ro)).value
        self.max_steps = self.declare_parameter('max_steps', 0, ParameterDescriptor(
            description='stop after this many steps (0: whole cycle)', integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)], **ro)).value
        self.max_lead_steps = self.declare_parameter('max_lead_steps', C.STEP_HISTORY // 2, ParameterDescriptor(
            description='realtime: hold the reference while the graph is this many steps behind (the '
            'nodes accept and the step topics keep at most contract.STEP_HISTORY steps)',
            integer_range=[IntegerRange(from_value=1, to_value=C.STEP_HISTORY - 1, step=1)], **ro)).value
        self.step_timeout_s = self.declare_parameter('step_timeout_s', 2.0, _float_desc('lockstep: re-send a step after this wall time', 0.01, 3600.0)).value
        self.start_timeout_s = self.declare_parameter('start_timeout_s', 30.0, _float_desc('wait this long for the graph', 0.0, 3600.0)).value
        self.stats_json = self.declare_parameter('stats_json', '', ParameterDescriptor(
            description='write step timing statistics here at the end', **ro)).value
        if self.mode not in ('lockstep', 'realtime'):
            raise ValueError(f"parameter 'mode': expected lockstep or realtime, got {self.mode!r}")
        t, v, g, d = reference_points((rec.cycle if rec else load_cycle(cycle)).scaled(scale), self.dt_s)
        self.v, self.g, self.d = v, g, d
        self.steps_per_loop = len(t) - 1
        total = self.steps_per_loop * self.loops
        self.total_steps = min(total, self.max_steps) if self.max_steps else total
        self.dt_ns = int(round(self.dt_s * 1e9))
        self.cycle_name = cycle
        self.done_future = Future()
        self.k = 0
        self.started = False
        self.wall_sent = 0.0
        self.periods = array('d')       # step periods (wall s): 8 bytes a step, not a float object
        self.overruns = 0
        self.held = 0                   # realtime: times the reference was held (graph too far behind)
        self.held_s = 0.0               # and the wall time it was held
        self.holding_since = None
        self.completed = -1
        self.pub_clock = intra.publisher(self, Clock, C.CLOCK, C.CLOCK_QOS)
        self.pub_ref = intra.publisher(self, X.JointState, C.REFERENCE, C.STEP_QOS)
        self.pub_event = self.create_publisher(Header, C.CYCLE_EVENT, C.LATCHED_QOS)
        self.diag = Diagnostics(self)
        intra.subscription(self, JointState, C.JOINT_STATES, self.diag.guard(self.on_plant_state, C.JOINT_STATES), C.STEP_QOS)
        self._clock_msg = Clock()
        self._ref = None
        self.t_start = time.monotonic()
        self.wait_timer = self.create_timer(0.02, self.check_ready)
        self.guard = None
        self.get_logger().info(f'{cycle} x {scale:g}: {self.total_steps} steps of {self.dt_s:g} s, {self.mode}')

    # --- start-up: wait until every subscriber of the graph is there ---------------------
    def missing(self) -> list[str]:
        out = []
        need = dict(C.MIN_SUBSCRIBERS)
        for topic in filter(None, self.extra_subscribers):
            need[topic] = need.get(topic, 0) + 1
        for topic, n in need.items():
            have = intra.subscriber_count(self, topic)
            if have < n:
                out.append(f'{topic} ({have}/{n} subscribers)')
        for topic, pub in ((C.REFERENCE, self.pub_ref), (C.CYCLE_EVENT, self.pub_event)):
            matched = pub.get_subscription_count()      # seen from this writer: matched
            if matched < need[topic] and not any(m.startswith(topic + ' ') for m in out):
                out.append(f'{topic} ({matched}/{need[topic]} matched)')
        return out

    def check_ready(self):
        miss = self.missing()
        if miss and time.monotonic() - self.t_start < self.start_timeout_s:
            return
        self.wait_timer.cancel()
        if miss:
            self.get_logger().warn(f'starting without a complete graph: missing {", ".join(miss)}')
        self.started = True
        self.t_run = time.monotonic()
        if self.mode == 'lockstep':
            self.guard = self.create_timer(self.step_timeout_s, self.resend)
            self.send(0)
        else:
            self.send(0)
            self.rt_timer = self.create_timer(self.dt_s / self.factor, self.tick)

    def stamp(self, k: int) -> int:
        return k * self.dt_ns

    def send(self, k: int):
        i = k % self.steps_per_loop
        ns = self.stamp(k)
        # In-process subscribers get the published object itself (ev_msgs_py.intra), so a message
        # is refilled only in lockstep, where step k+1 is sent after every node has had step k. A
        # realtime tick can come before the queue has delivered the last one: a new message.
        reuse = self.mode == 'lockstep' and k == self.k + 1
        clock = self._clock_msg if reuse else Clock()
        clock.clock.sec, clock.clock.nanosec = ns // X.NS, ns % X.NS
        self.pub_clock.publish(clock)
        self._clock_msg = clock
        self._ref = X.labelled(ns, C.REFERENCE_FIELDS, (
            self.v[i], self.v[i + 1], self.dt_s, self.g[i], self.d[i], float(k), float(k // self.steps_per_loop)),
            msg=self._ref if reuse else None)
        self.pub_ref.publish(self._ref)
        now = time.monotonic()
        if self.wall_sent:
            self.periods.append(now - self.wall_sent)
        self.wall_sent = now
        self.k = k

    def resend(self):
        if self.completed < self.k and self.k < self.total_steps:
            self.get_logger().warn(f'step {self.k} not complete after {self.step_timeout_s:g} s: sending it again')
            self.diag.warn('re-sent', f'step {self.k} not complete after {self.step_timeout_s:g} s: re-sent')
            self.send(self.k)

    def on_plant_state(self, msg: JointState):
        X.read_wheel_velocities(msg)
        ns = X.stamp_ns(msg.header.stamp)
        if ns % self.dt_ns:
            raise X.ContractError(f'stamp {ns / X.NS:.4f} s is not on the {self.dt_s:g} s step grid')
        k_done = ns // self.dt_ns - 1
        if k_done > self.k:
            raise X.ContractError(f'stamp {ns / X.NS:.3f} s is ahead of the step in flight ({self.stamp(self.k) / X.NS:.3f} s)')
        if k_done <= self.completed:
            return
        self.completed = k_done
        self.diag.step(ns, self.diag_values)
        if k_done + 1 >= self.total_steps:
            self.finish()
        elif self.mode == 'lockstep' and k_done == self.k:
            if self.guard:
                self.guard.reset()
            self.send(self.k + 1)
        elif self.holding_since is not None and self.k - k_done <= self.max_lead_steps // 2:
            self.release()

    def tick(self):
        if self.k + 1 >= self.total_steps:
            return
        behind = self.k - self.completed
        if behind >= self.max_lead_steps:
            # a graph further behind would lose steps off the topics' history and reject stamps
            # beyond its window: hold the clock until it is half way back (real time slips, said
            # in the stats and diagnostics). The timer stops meanwhile: at a short period its
            # ticks alone would keep the executor from the graph's messages.
            if not self.held:
                self.get_logger().warn(f'the graph is {behind} steps behind real time: holding the reference')
            self.holding_since = time.monotonic()
            self.rt_timer.cancel()
            self.diag.warn('holding', f'graph {behind} steps behind real time: reference held')
            return
        if behind > 0:
            self.overruns += 1          # the last step is not complete when the next is due
        self.send(self.k + 1)

    def release(self):
        """The graph is half way back from a hold: real time goes on from here."""
        self.held_s += time.monotonic() - self.holding_since
        self.held += 1
        self.holding_since = None
        self.wall_sent = 0.0            # the held period is not a step period
        self.rt_timer.reset()

    def finish(self):
        if self.done_future.done():
            return
        wall = time.monotonic() - self.t_run
        sim = self.total_steps * self.dt_s
        stats = {'steps': self.total_steps, 'sim_time_s': sim, 'wall_time_s': wall,
                 'realtime_factor': sim / wall if wall > 0 else float('inf'), 'mode': self.mode}
        if self.periods:
            p = np.array(self.periods)
            target = self.dt_s / self.factor if self.mode == 'realtime' else 0.0
            stats.update(period_mean_s=float(p.mean()), period_p99_s=float(np.percentile(p, 99)),
                         jitter_p99_s=float(np.percentile(np.abs(p - target), 99)) if target else None,
                         overruns=self.overruns, overrun_share=self.overruns / max(len(p), 1))
            if self.mode == 'realtime':
                stats.update(holds=self.held, held_s=self.held_s)
        self.stats = stats
        self.write_stats(stats)
        self.pub_event.publish(X.event(self.stamp(self.total_steps), 'cycle_end'))
        self.get_logger().info(f'cycle done: {sim:.1f} s sim in {wall:.2f} s wall ({stats["realtime_factor"]:.0f}x)')
        for t in (self.guard, getattr(self, 'rt_timer', None)):
            if t:
                t.cancel()
        self.done_future.set_result(stats)

    def close(self):
        """Before the node goes: the end event reaches its matched readers (a short run can end
        before a reader in another process has acknowledged it, and the writer's history goes
        with the node)."""
        if self.done_future.done():
            from rclpy.duration import Duration
            self.pub_event.wait_for_all_acked(Duration(seconds=2.0))
        elif self.started:
            # stopped before the end (Ctrl-C, SIGTERM): say how far the cycle got
            self.write_stats({'steps': self.total_steps, 'mode': self.mode, 'interrupted': True,
                              'sim_time_s': self.k * self.dt_s, 'steps_completed': self.completed + 1,
                              'wall_time_s': time.monotonic() - self.t_run})

    def write_stats(self, stats: dict):
        if self.stats_json:
            with open(self.stats_json, 'w') as f:
                json.dump(stats, f, indent=2)

    def diag_values(self) -> dict:
        wall = time.monotonic() - self.t_run
        sim = (self.completed + 1) * self.dt_s
        return {'sim_time_s': sim, 'step': self.completed + 1, 'steps': self.total_steps, 'mode': self.mode,
                'realtime_factor': sim / wall if wall > 0 else 0.0, 'cycle': self.cycle_name}

    def progress(self) -> tuple[float, float]:
        return (self.completed + 1) * self.dt_s, self.total_steps * self.dt_s


def main(args=None):
    return run_node(CyclePlayer, args)


if __name__ == '__main__':
    raise SystemExit(main())
