"""Start the ev-drivetrain graph without ros2 launch: composed (one process, EventsExecutor) or
one process per node (as ros2 run would), with supervision."""
from __future__ import annotations

import importlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

LOOPBACK_ENV = {'ROS_LOCALHOST_ONLY': '1', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


@dataclass
class NodeSpec:
    package: str
    executable: str
    name: str
    params: dict = field(default_factory=dict)

    @property
    def factory(self):
        mod, cls = NODE_CLASSES[(self.package, self.executable)]
        return getattr(importlib.import_module(mod), cls)


NODE_CLASSES = {
    ('ev_cycle_player', 'cycle_player'): ('ev_cycle_player.cycle_player_node', 'CyclePlayer'),
    ('ev_vcu', 'vcu'): ('ev_vcu.vcu_node', 'VcuNode'),
    ('ev_motor_sim', 'motor_sim'): ('ev_motor_sim.motor_sim_node', 'MotorSimNode'),
    ('ev_motor_sim', 'vehicle_sim'): ('ev_motor_sim.vehicle_sim_node', 'VehicleSimNode'),
    ('ev_motor_sim', 'loss_accountant'): ('ev_motor_sim.loss_accountant_node', 'LossAccountantNode'),
    ('ev_bringup', 'bag_recorder'): ('ev_bringup.recorder', 'BagRecorder'),
}


class Interrupted(Exception):
    """The run was stopped by SIGINT or SIGTERM (the graph and any bag were closed)."""

    def __init__(self, signum: int, sim_time_s: float | None):
        self.signum, self.sim_time_s = signum, sim_time_s
        name = signal.Signals(signum).name
        at = f'{sim_time_s:.1f} s' if sim_time_s is not None else 'unknown'
        super().__init__(f'interrupted by {name} at sim time {at}')


class SignalFlag:
    """SIGINT and SIGTERM set a flag instead of killing the process (so the graph and the bag are
    closed in order); the previous handlers come back on exit. Main thread only (else a no-op)."""

    def __init__(self):
        self.signum = None
        self.old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self._set)
        return self

    def _set(self, signum, frame):
        if self.signum is None:
            self.signum = signum

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


@dataclass
class GraphOptions:
    cycle: str = 'udds'
    speed_scale: float = 0.5
    front: str = 'pmsm1'
    rear: str = 'pmsm2'
    strategy: str = 'elrs'
    dt_s: float = 0.1
    mode: str = 'lockstep'
    realtime_factor: float = 1.0
    loops: int = 1
    max_steps: int = 0
    namespace: str = ''
    summary_json: str = ''
    timeseries_csv: str = ''
    stats_json: str = ''
    time_constant_s: float = 0.01
    record_dir: str = ''                          # record a rosbag2 bag here ('' = no recording)
    record_storage: str = 'mcap'                  # mcap or sqlite3
    record_topics: list = field(default_factory=list)   # relative graph topics ([] = all)
    extra: dict = field(default_factory=dict)     # node name -> extra parameters
    intra_process: bool = True                    # composed: in-process delivery (ev_msgs_py.intra)


def graph_spec(o: GraphOptions, processes: bool = False) -> list[NodeSpec]:
    strategy, beta = o.strategy, 0.5
    if strategy.startswith(('beta=', 'fixed=')):
        strategy, beta = 'fixed', float(strategy.split('=', 1)[1])
    specs = [
        NodeSpec('ev_cycle_player', 'cycle_player', 'cycle_player', {
            'cycle': o.cycle, 'speed_scale': float(o.speed_scale), 'dt_s': float(o.dt_s), 'mode': o.mode,
            'realtime_factor': float(o.realtime_factor), 'loops': int(o.loops), 'max_steps': int(o.max_steps),
            'stats_json': o.stats_json}),
        NodeSpec('ev_vcu', 'vcu', 'vcu', {'front_motor_params': o.front, 'rear_motor_params': o.rear,
                                          'strategy': strategy, 'beta': float(beta)}),
    ]
    for w in ('fl', 'fr', 'rl', 'rr'):
        specs.append(NodeSpec('ev_motor_sim', 'motor_sim', f'motor_{w}', {
            'wheel': w, 'motor_params': o.front if w[0] == 'f' else o.rear,
            'time_constant_s': float(o.time_constant_s)}))
    motors = {'front_motor_params': o.front, 'rear_motor_params': o.rear}   # a failed drive's drag
    plant = dict(motors)
    if o.mode == 'realtime' and processes:
        # (composed, a motor cannot go silent alone, but a pause of the whole process could
        # outlast a short timeout while its answers wait in the queue: the node default stays)
        plant['motor_timeout_s'] = realtime_motor_timeout_s(o.dt_s, o.realtime_factor)
    specs.append(NodeSpec('ev_motor_sim', 'vehicle_sim', 'vehicle_sim', plant))
    specs.append(NodeSpec('ev_motor_sim', 'loss_accountant', 'loss_accountant', {**motors,
        'summary_json': o.summary_json, 'timeseries_csv': o.timeseries_csv,
        'cycle': o.cycle, 'strategy': o.strategy, 'front': o.front, 'rear': o.rear}))
    if o.record_dir:
        from .recorder import STEP_TOPICS, check_topics, default_topics
        topics = check_topics(o.record_topics or default_topics())
        # the player waits for the recorder's step subscriptions too: no step is lost in the bag
        extra = [t for t in topics if t in STEP_TOPICS]
        if extra:
            specs[0].params['extra_subscribers'] = extra
        specs.append(NodeSpec('ev_bringup', 'bag_recorder', 'bag_recorder', {
            'bag_dir': o.record_dir, 'storage': o.record_storage, 'topics': topics}))
    unknown = sorted(set(o.extra) - {s.name for s in specs})
    if unknown:
        raise ValueError(f"parameters for '{unknown[0]}': no such node in the graph "
                         f"(nodes: {', '.join(s.name for s in specs)})")
    for s in specs:
        s.params.update(o.extra.get(s.name, {}))
    return specs


def realtime_motor_timeout_s(dt_s: float, factor: float) -> float:
    """The plant's motor_timeout_s in realtime --processes mode: 5 step periods of wall time, within
    [0.5, 5] s. The VCU marks a silent motor failed after motor_stale_steps (3) timeouts; with the
    lockstep default of 5 s a killed motor held a 10 Hz graph at 5x real time for 15 s, 750 steps
    behind the player."""
    return min(5.0, max(0.5, 5.0 * dt_s / factor))


def ros_args(spec: NodeSpec, namespace: str) -> list[str]:
    args = ['--ros-args', '-r', f'__node:={spec.name}']
    if namespace:
        args += ['-r', f'__ns:={namespace if namespace.startswith("/") else "/" + namespace}']
    for k, v in spec.params.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, (list, tuple)):
            v = json.dumps(list(v))          # a YAML flow sequence
        elif isinstance(v, str):
            v = json.dumps(v) if (v == '' or v.lower() in ('true', 'false') or _numeric(v)) else v
        args += ['-p', f'{k}:={v}']
    return args


def _numeric(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


class Progress:
    """Sim time / cycle length on stderr, one line updated in place (only on a terminal)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self.last = 0.0

    def show(self, sim_s: float, total_s: float, force: bool = False):
        now = time.monotonic()
        if not self.enabled or (now - self.last < 0.5 and not force) or total_s <= 0:
            return
        self.last = now
        sys.stderr.write(f'\r  sim {sim_s:8.1f} / {total_s:.1f} s ({100 * sim_s / total_s:5.1f} %)')
        sys.stderr.flush()

    def done(self):
        if self.enabled:
            sys.stderr.write('\n')


def run_composed(o: GraphOptions, progress: bool = True, timeout_s: float | None = None) -> dict:
    """All nodes in this process on one EventsExecutor. Returns the final summary (+ 'player', and
    'bag' when recording). SIGINT/SIGTERM (main thread): the graph and the bag are closed and
    Interrupted is raised (within about one 0.25 s spin slice)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.task import Future

    from ev_msgs_py import intra
    from ev_msgs_py.node_main import spin_until

    ctx = rclpy.Context()
    rclpy.init(context=ctx)      # a non-default context: rclpy installs no signal handlers
    nodes = {}
    ex = EventsExecutor(context=ctx)
    if o.intra_process:
        intra.enable(ctx, ex.create_task)
    with SignalFlag() as flag:
        try:
            ns = o.namespace if not o.namespace or o.namespace.startswith('/') else '/' + o.namespace
            for spec in graph_spec(o):
                if flag.signum:
                    raise Interrupted(flag.signum, None)
                overrides = [Parameter(k, value=v) for k, v in spec.params.items()]
                node = spec.factory(node_name=spec.name, namespace=ns or None, context=ctx,
                                    parameter_overrides=overrides)
                nodes[spec.name] = node
                ex.add_node(node)
            player, acc, rec = nodes['cycle_player'], nodes['loss_accountant'], nodes.get('bag_recorder')
            waits = [acc.done_future] + ([rec.done_future] if rec else [])
            all_done = Future()

            def check(_=None):
                if all(f.done() for f in waits) and not all_done.done():
                    all_done.set_result(True)
            for f in waits:
                f.add_done_callback(check)
            bar = Progress(progress)
            stop = threading.Event()

            def show():
                while not stop.wait(0.5):
                    bar.show(*player.progress())
            t = threading.Thread(target=show, daemon=True)
            t.start()

            class _Running:            # spin_until's context: stops on shutdown or a signal
                @staticmethod
                def ok():
                    return ctx.ok() and flag.signum is None
            spin_until(ex, all_done, _Running, timeout_s)
            stop.set()
            if flag.signum is not None:
                bar.done()
                # the step being played (the player's own count of completed steps can lag in realtime mode)
                raise Interrupted(flag.signum, max(player.progress()[0], getattr(player, 'k', 0) * player.dt_s))
            if not all_done.done():
                raise TimeoutError(f'the graph did not finish within {timeout_s} s '
                                   f'(sim time {player.progress()[0]:.1f} s)')
            bar.show(*player.progress(), force=True)
            bar.done()
            summary = dict(acc.done_future.result())
            summary['player'] = getattr(player, 'stats', {})
            if rec:
                summary['bag'] = {'path': rec.path, 'storage': rec.storage, 'message_count': dict(rec.counts)}
            return summary
        finally:
            for n in nodes.values():
                close = getattr(n, 'close', None)
                if close:
                    close()          # the recorder writes the bag's index and metadata.yaml here
                ex.remove_node(n)
                n.destroy_node()
            ex.shutdown()
            intra.disable(ctx)
            rclpy.shutdown(context=ctx)


def node_command(package: str, executable: str) -> list[str]:
    """The command ros2 run would start: <prefix>/lib/<pkg>/<exe> via the ament index, else the
    package's console-script entry point run with this Python."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise LookupError(f"package '{package}' not found in the ament index "
                          f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r})") from None
    path = os.path.join(prefix, 'lib', package, executable)
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return [path]
    from importlib.metadata import entry_points
    for ep in entry_points(group='console_scripts'):
        if ep.name == executable and ep.dist is not None and ep.dist.name.replace('-', '_') == package:
            mod, fn = ep.value.split(':')
            code = f'import sys; sys.argv[0] = {executable!r}; from {mod} import {fn}; sys.exit({fn}())'
            return [sys.executable, '-c', code]
    raise LookupError(f"no executable '{executable}' in package '{package}'")


def child_env(network: bool, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    if not network:
        env.update(LOOPBACK_ENV)
    env.update(extra or {})
    return env


def _die_with_parent():
    """In the child before exec (Linux): SIGTERM when the supervising process dies, even by
    SIGKILL, so no node outlives an `ev run` that was killed."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class Supervisor:
    """Children in their own process groups; if one ends unexpectedly the rest are stopped."""

    def __init__(self):
        self.children: list[tuple[NodeSpec, subprocess.Popen, str]] = []

    def start(self, spec: NodeSpec, namespace: str, env: dict, logdir: str, log_suffix: str = ''):
        log = os.path.join(logdir, f'{spec.name}{log_suffix}.log')
        f = open(log, 'w')
        cmd = node_command(spec.package, spec.executable) + ros_args(spec, namespace)
        p = subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, preexec_fn=_die_with_parent)
        f.close()
        self.children.append((spec, p, log))
        return p

    def stop(self, grace_s: float = 3.5):
        """SIGINT to every child (each closes cleanly: the recorder closes its bag), SIGKILL to those
        still running after ``grace_s``."""
        for _, p, _ in self.children:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for _, p, _ in self.children:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()

    @staticmethod
    def tail(log: str, n: int = 5) -> str:
        try:
            with open(log) as f:
                lines = [ln.rstrip() for ln in f.readlines() if ln.strip()]
            return '\n    '.join(lines[-n:])
        except OSError:
            return ''


class CheckpointWatch:
    """The graph's sim time seen from the supervising process: the end of the loss accountant's
    checkpoint (written each sim second), read at most twice a second. For progress and the
    interrupt message. No DDS here: a clock subscriber in this process would cost one more
    inter-process delivery a step (0.2-0.6 ms of CPU a step measured, on the cores the nodes need)."""

    def __init__(self, o: GraphOptions):
        self.o = o
        self.read_at = 0.0
        self.last: float | None = None

    @property
    def sim_s(self) -> float | None:
        now = time.monotonic()
        if now - self.read_at >= 0.5:
            self.read_at = now
            t = _checkpoint_sim_s(self.o)
            self.last = t if t is not None else self.last
        return self.last


def run_processes(o: GraphOptions, network: bool = False, progress: bool = True,
                  timeout_s: float | None = None, env_extra: dict | None = None) -> dict:
    """Each node its own process. Returns the final summary; raises RuntimeError on a failure and
    Interrupted on SIGINT/SIGTERM (main thread; every child is stopped with SIGINT first, so the
    recorder closes its bag)."""
    tmp = tempfile.mkdtemp(prefix='ev_run_')
    if not o.summary_json:
        o.summary_json = os.path.join(tmp, 'summary.json')
    if not o.stats_json:
        o.stats_json = os.path.join(tmp, 'player_stats.json')
    env = child_env(network, env_extra)
    sup = Supervisor()
    bar = Progress(progress)
    t0, t_wall0 = time.monotonic(), time.time()
    watch = CheckpointWatch(o)
    with SignalFlag() as flag:
        try:
            specs = graph_spec(o, processes=True)
            for spec in specs:
                if flag.signum:
                    break
                sup.start(spec, o.namespace, env, tmp)
            finishers = {'cycle_player', 'loss_accountant'} | ({'bag_recorder'} if o.record_dir else set())
            total_s = None
            survived: set[str] = set()
            respawns = 0
            while True:
                if flag.signum is not None:
                    sup.stop()      # the player and the accountant write their files on the way out
                    raise Interrupted(flag.signum, _interrupted_sim_s(o, since=t_wall0))
                ended = [(s, p, log) for s, p, log in sup.children if p.poll() is not None]
                for s, p, log in ended:
                    if s.name.startswith('motor_') and s.name not in survived:
                        # a drive failure is survived: the VCU takes the motor out of the split
                        survived.add(s.name)
                        print(f"ev run: node '{s.name}' exited with code {p.returncode}; the graph goes on "
                              f"without it (the VCU marks the motor failed)", file=sys.stderr)
                    elif s.name == 'loss_accountant' and p.returncode != 0 and respawns < 3:
                        respawns += 1
                        print(f"ev run: node 'loss_accountant' exited with code {p.returncode}; restarting it "
                              f"from its checkpoint ({respawns}/3)", file=sys.stderr)
                        sup.children.remove((s, p, log))
                        sup.start(NodeSpec(s.package, s.executable, s.name, {**s.params, 'resume': True}),
                                  o.namespace, env, tmp, log_suffix=f'.{respawns}')
                    elif s.name.startswith('motor_'):
                        pass
                    elif s.name not in finishers or p.returncode != 0:
                        raise RuntimeError(f"node '{s.name}' exited with code {p.returncode}; stopping the graph. "
                                           f"Last lines of its log ({log}):\n    {sup.tail(log)}")
                ended = [(s, p, log) for s, p, log in sup.children if p.poll() is not None]
                if {s.name for s, _, _ in ended} >= finishers:
                    break
                if timeout_s is not None and time.monotonic() - t0 > timeout_s:
                    raise TimeoutError(f'the graph did not finish within {timeout_s} s')
                sim_s = watch.sim_s if bar.enabled else None
                if sim_s is not None:
                    total_s = total_s or _cycle_length_s(o)
                    if total_s:
                        bar.show(sim_s, total_s)
                time.sleep(0.05)    # supervision poll of child processes (not a synchronisation)
            with open(o.summary_json) as f:
                summary = json.load(f)
            try:
                with open(o.stats_json) as f:
                    summary['player'] = json.load(f)
            except OSError:
                summary['player'] = {}
            if o.record_dir:
                summary['bag'] = {'path': os.path.abspath(o.record_dir), 'storage': o.record_storage}
            return summary
        finally:
            sup.stop()
            bar.done()


def _interrupted_sim_s(o: GraphOptions, since: float) -> float | None:
    """The sim time an interrupted --processes run had reached: the step the player was playing
    (its stats file, written on the way out), else where the accountant's record ends (partial
    summary, then checkpoint). Files older than ``since`` (a time.time()) are from another run."""
    for path, key in ((o.stats_json, 'sim_time_s'), (o.summary_json, 'sim_end_s')):
        try:
            if os.path.getmtime(path) >= since:
                with open(path) as f:
                    return float(json.load(f)[key])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return _checkpoint_sim_s(o)


def _checkpoint_sim_s(o: GraphOptions) -> float | None:
    """Sim time of the accountant's last checkpoint (each sim second), None before the first."""
    path = o.extra.get('loss_accountant', {}).get('checkpoint_json') or o.summary_json + '.checkpoint.json'
    try:
        with open(path) as f:
            return json.load(f)['last_end_ns'] / 1e9
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _cycle_length_s(o: GraphOptions) -> float | None:
    """Sim length of the run (for the progress line), None if it cannot be worked out."""
    try:
        from ev_core.closed_loop import reference_points
        from ev_core.cycles import load_cycle
        from ev_msgs_py.bag import is_bag_cycle, recorded_reference
        if is_bag_cycle(o.cycle):
            steps = recorded_reference(o.cycle).steps
        else:
            steps = len(reference_points(load_cycle(o.cycle).scaled(o.speed_scale), o.dt_s)[0]) - 1
        steps *= o.loops
        if o.max_steps:
            steps = min(steps, o.max_steps)
        return steps * o.dt_s
    except Exception:
        return None
