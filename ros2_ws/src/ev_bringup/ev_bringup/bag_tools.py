"""What `ev bag` does with a recorded bag: info (like ``ros2 bag info``), the loss report
recomputed from the recorded motor states and VCU status (the loss_accountant's bookkeeping,
ev_core.closed_loop.Accountant), and standalone recording of a running graph."""
from __future__ import annotations

import os
from pathlib import Path

from ev_msgs_py import contract as C
from ev_msgs_py.bag import BagError, find_connections, open_bag


def _du(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob('*') if f.is_file())


def bag_info(path) -> dict:
    """Storage, files, size, duration, start/end (ns, sim time for graph bags), and per topic its
    type, message count, type hash and offered QoS."""
    import yaml
    p = Path(path)
    with open_bag(p) as reader:
        meta_text = (p / 'metadata.yaml').read_text()
        meta = yaml.safe_load(meta_text)['rosbag2_bagfile_information']
        topics = []
        for c in sorted(reader.connections, key=lambda c: c.topic):
            topics.append({'topic': c.topic, 'type': c.msgtype, 'message_count': c.msgcount,
                           'type_description_hash': c.digest,
                           'serialization_format': c.ext.serialization_format,
                           'offered_qos_profiles': len(c.ext.offered_qos_profiles)})
        start, end = reader.start_time, reader.end_time - 1     # rosbags' end_time is exclusive
        count = reader.message_count
    if not count:
        start = end = 0
    return {'path': str(p.resolve()), 'storage': meta.get('storage_identifier', ''),
            'version': meta.get('version'), 'files': list(meta.get('relative_file_paths', [])),
            'size_bytes': _du(p), 'duration_s': (end - start) / 1e9 if count else 0.0,
            'start_ns': start, 'end_ns': end, 'message_count': count, 'topics': topics}


def format_info(info: dict) -> str:
    def size(n):
        for unit in ('B', 'KiB', 'MiB', 'GiB'):
            if n < 1024 or unit == 'GiB':
                return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
            n /= 1024
    w = max([len(t['topic']) for t in info['topics']] + [5])
    tw = max([len(t['type']) for t in info['topics']] + [4])
    lines = [f"Files:             {', '.join(info['files'])}",
             f"Bag size:          {size(info['size_bytes'])}",
             f"Storage id:        {info['storage']} (rosbag2 metadata version {info['version']})",
             f"Duration:          {info['duration_s']:.3f} s",
             f"Start:             {info['start_ns'] / 1e9:.3f} s (sim time)",
             f"End:               {info['end_ns'] / 1e9:.3f} s (sim time)",
             f"Messages:          {info['message_count']}",
             f"Topic information: {len(info['topics'])} topics"]
    for t in info['topics']:
        lines.append(f"  {t['topic']:<{w}}  {t['type']:<{tw}}  {t['message_count']:>8} msgs  "
                     f"{t['serialization_format']}  {t['type_description_hash'][:19]}...")
    return '\n'.join(lines)


def _labelled(msg, labels, where):
    if list(msg.name) != list(labels) or len(msg.position) != len(labels):
        raise BagError(f'{where}: not the contract labelled vector (labels {list(msg.name)[:3]}...)')
    return dict(zip(labels, (float(x) for x in msg.position)))


def bag_report(path, battery: str = 'battery', vehicle: str = 'vehicle', front: str | None = None,
               rear: str | None = None, inverter: str = 'inverter') -> dict:
    """The energy summary recomputed from a bag: each step's ``vcu/status`` and the
    ``motors/<w>/state`` of its stamp go through ev_core.closed_loop.Accountant in stamp order, as
    the loss_accountant does: a drive the status counts failed, or one that sent no state for the
    step, adds its failed-drive state (open-circuit drag; ev_core.closed_loop.step_motor_states).
    Steps after the last recorded motor state (an interrupted recording) are left out and counted
    as ``incomplete_steps``. Labels (cycle, strategy, front, rear) come from the recorded final
    ``loss/summary`` if there is one; the front/rear motors (for a failed drive's drag) from
    ``front``/``rear``, else those labels, else pmsm1/pmsm2. Same keys as the accountant's final
    summary."""
    from ev_core import closed_loop as CL
    from ev_core.drivetrain import Drivetrain
    from ev_core.params import load_battery, load_inverter, load_motor, load_vehicle
    p = Path(path)
    veh = load_vehicle(vehicle)
    acc = CL.Accountant(load_battery(battery), veh.wheel_radius_m)
    motors: dict[int, dict[str, dict]] = {}
    vcu: dict[int, dict] = {}
    labels: dict[str, str] = {}
    complete = False            # no final summary recorded: an interrupted run
    with open_bag(p) as reader:
        by_topic = {}
        for topic in [C.motor_state_topic(w) for w in C.WHEELS] + [C.VCU_STATUS]:
            conns = find_connections(reader, topic, p)
            if not conns:
                raise BagError(f'{p}: no {topic!r} topic in the bag: the report needs the four motor '
                               f'states and the VCU status')
            for c in conns:
                by_topic[c.id] = topic
        summary_conns = find_connections(reader, C.SUMMARY, p)
        for conn, _, raw in reader.messages(connections=[c for c in reader.connections if c.id in by_topic]):
            topic = by_topic[conn.id]
            msg = reader.deserialize(raw, conn.msgtype)
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if topic == C.VCU_STATUS:
                vcu[ns] = _labelled(msg, C.VCU_FIELDS, f'{p}: {conn.topic}')
            else:
                motors.setdefault(ns, {})[topic.split('/')[1]] = _labelled(msg, C.MOTOR_FIELDS, f'{p}: {conn.topic}')
        for conn, _, raw in reader.messages(connections=summary_conns):
            msg = reader.deserialize(raw, conn.msgtype)
            for st in msg.status:
                if st.message == 'final summary':
                    kv = {kv.key: kv.value for kv in st.values}
                    labels = {k: kv[k] for k in ('cycle', 'strategy', 'front', 'rear') if k in kv}
                    complete = kv.get('complete', 'True') == 'True'
    last_state_ns = max(motors, default=-1)
    avail = {ns: [v[f'{w}_available'] > 0.5 for w in C.WHEELS] for ns, v in vcu.items()}
    # a state missing before the last recorded one: the accountant counted that drive failed
    steps = sorted(ns for ns in vcu if ns < last_state_ns
                   or all(w in motors.get(ns, {}) for w, a in zip(C.WHEELS, avail[ns]) if a))
    if not steps:
        raise BagError(f'{p}: no complete step (the VCU status and the motor states of one stamp)')
    drives = Drivetrain.four_wheel(load_motor(front or labels.get('front', 'pmsm1')),
                                   load_motor(rear or labels.get('rear', 'pmsm2')),
                                   load_inverter(inverter)).drives
    end_ns = None
    loops, cur, start = [], None, None      # per-loop energies as the accountant keeps them

    def close_loop(t_s):
        e0 = start['energy_j']
        loops.append({'loop': int(cur), 'start_s': start['time_s'], 'end_s': t_s,
                      'steps': acc.steps - start['steps'],
                      'energy_j': {k: v - e0[k] for k, v in acc.energy_j.items()}})
    for ns in steps:
        v = vcu[ns]
        li = v.get('loop_index', 0.0)
        if li != cur:
            if cur is not None:
                close_loop(ns / 1e9)
            cur, start = li, {'time_s': ns / 1e9, 'energy_j': dict(acc.energy_j), 'steps': acc.steps}
        acc.add(CL.step_motor_states(drives, C.WHEELS, avail[ns], motors.get(ns, {}),
                                     v['speed_mps'] / veh.wheel_radius_m), v, v['step_s'])
        end_ns = ns + int(round(v['step_s'] * 1e9))
    close_loop(end_ns / 1e9)
    out = acc.summary(**labels)
    out['loops'] = loops
    out['sim_end_s'] = end_ns / 1e9
    out['complete'] = complete
    incomplete = len(set(motors) | set(vcu)) - len(steps)
    if incomplete:
        out['incomplete_steps'] = incomplete
    return out


def record(bag_dir: str, storage: str = 'mcap', topics=None, namespace: str = '',
           stop_at_cycle_end: bool = True, progress: bool = True) -> dict:
    """Record a running graph (standalone) until cycle_end + all steps, or SIGINT/SIGTERM.
    Returns {'path', 'storage', 'message_count', 'interrupted'}."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter

    from ev_msgs_py.node_main import spin_until

    from .graph import SignalFlag
    from .recorder import BagRecorder, check_storage, check_topics, default_topics
    check_storage(storage)
    topics = check_topics(topics or default_topics())
    path = os.path.abspath(bag_dir)
    if os.path.exists(path):
        raise OSError(f'{path}: the bag directory exists already (rosbag2 bags are never overwritten)')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ns = namespace if not namespace or namespace.startswith('/') else '/' + namespace
    node = None
    ex = EventsExecutor(context=ctx)
    with SignalFlag() as flag:
        try:
            node = BagRecorder(namespace=ns or None, context=ctx, parameter_overrides=[
                Parameter('bag_dir', value=path), Parameter('storage', value=storage),
                Parameter('topics', value=topics), Parameter('stop_at_cycle_end', value=bool(stop_at_cycle_end))])
            ex.add_node(node)

            class _Running:
                @staticmethod
                def ok():
                    return ctx.ok() and flag.signum is None
            spin_until(ex, node.done_future, _Running)
            return {'path': path, 'storage': storage, 'message_count': dict(node.counts),
                    'interrupted': flag.signum is not None}
        finally:
            if node is not None:
                node.close()
                ex.remove_node(node)
                node.destroy_node()
            ex.shutdown()
            rclpy.shutdown(context=ctx)
