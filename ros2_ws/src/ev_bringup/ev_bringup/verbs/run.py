"""ev run: the whole graph on a drive cycle (default: the paper's case)."""
from __future__ import annotations

import os
import sys

from ..cli import print_json

DESCRIPTION = 'run the ROS 2 graph over a drive cycle and print the loss table'


def add_arguments(p):
    p.add_argument('--cycle', default='udds',
                   help='udds (default), hwfet, nedc, a CSV path, or bag:DIR (replay the reference of a recorded run)')
    p.add_argument('--speed-scale', type=float, default=None,
                   help='speed multiplier (default 0.5; 1 for bag: cycles, which are recorded already scaled)')
    p.add_argument('--front', default='pmsm1', help='front motors (default pmsm1)')
    p.add_argument('--rear', default='pmsm2', help='rear motors (default pmsm2)')
    p.add_argument('--strategy', default='elrs', help='elrs (default), ass, or beta=<0..1>')
    p.add_argument('--dt', type=float, default=None,
                   help='control step in s (default 0.1; bag: cycles use the recorded step)')
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--realtime-factor', type=float, default=1.0, help='realtime mode: sim s per wall s')
    p.add_argument('--loops', type=int, default=1, help='play the cycle this many times back to back')
    p.add_argument('--max-steps', type=int, default=0, help='stop after this many steps (0: all)')
    p.add_argument('--summary-json', default='', help='write the final summary JSON here')
    p.add_argument('--timeseries-csv', default='', help='write the per-step time series CSV here')
    p.add_argument('--namespace', default='', help='namespace of the whole graph (isolates it)')
    p.add_argument('--processes', action='store_true', help='one process per node, as ros2 run would')
    p.add_argument('--no-intra-process', dest='intra_process', action='store_false',
                   help='composed mode: deliver between the nodes through DDS too (every node a full DDS '
                        'endpoint, as in --processes; slower)')
    p.add_argument('--network', action='store_true',
                   help='allow DDS discovery beyond this machine (default: loopback only)')
    p.add_argument('--record', default='', metavar='DIR',
                   help='record every topic of the graph into the rosbag2 bag DIR (must not exist)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='bag storage (default mcap)')
    p.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                   help='with --record: only these graph topics (relative names; default all)')
    p.add_argument('--timeout', type=float, default=None, help='give up after this many wall seconds')
    p.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    p.add_argument('-p', '--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                   help='set one node parameter, e.g. vehicle_sim:motor_timeout_s:=0.3 or '
                        'vcu:kp_nm_per_mps:=200 (repeatable; VALUE is YAML: number, true/false, text)')


def options(args):
    from ..graph import GraphOptions
    return GraphOptions(cycle=args.cycle, speed_scale=args.speed_scale, front=args.front, rear=args.rear,
                        strategy=args.strategy, dt_s=args.dt, mode=args.mode,
                        realtime_factor=args.realtime_factor, loops=args.loops, max_steps=args.max_steps,
                        namespace=args.namespace, summary_json=os.path.abspath(args.summary_json) if args.summary_json else '',
                        timeseries_csv=os.path.abspath(args.timeseries_csv) if args.timeseries_csv else '',
                        record_dir=os.path.abspath(args.record) if args.record else '',
                        record_storage=args.storage, record_topics=list(args.topics or []),
                        extra=parse_params(args.param), intra_process=args.intra_process)


def parse_params(items: list[str]) -> dict:
    """``NODE:NAME:=VALUE`` items -> {node: {name: value}}; VALUE parsed as YAML (safely)."""
    import yaml
    out: dict = {}
    for item in items:
        head, sep, text = item.partition(':=')
        node, _, name = head.partition(':')
        if not sep or not node or not name:
            raise ValueError(f'--param {item!r}: expected NODE:NAME:=VALUE, e.g. vehicle_sim:motor_timeout_s:=0.3')
        try:
            value = yaml.safe_load(text) if text else ''
        except yaml.YAMLError as exc:
            raise ValueError(f'--param {item!r}: value is not YAML: {exc}') from None
        if not isinstance(value, (bool, int, float, str)):
            raise ValueError(f'--param {item!r}: value must be a number, true/false or text')
        out.setdefault(node, {})[name] = value      # as ros2 run -p: 1 is an integer, 1.0 a double
    return out


def resolve_cycle(args):
    """--speed-scale and --dt defaults: 0.5 and 0.1 s; for bag:DIR the recorded reference is
    replayed as it was (scale 1 unless given, the recorded step; another --dt is an error)."""
    from ev_msgs_py.bag import is_bag_cycle, recorded_reference
    if is_bag_cycle(args.cycle):
        rec = recorded_reference(args.cycle)
        if args.dt is not None and args.dt != rec.dt_s:
            raise ValueError(f'--dt {args.dt:g}: {args.cycle} was recorded with a {rec.dt_s:g} s step '
                             f'(leave --dt out to replay it)')
        args.dt = rec.dt_s
        args.speed_scale = 1.0 if args.speed_scale is None else args.speed_scale
        rec.cycle.scaled(args.speed_scale)
        return
    from ev_core.cycles import load_cycle
    args.dt = 0.1 if args.dt is None else args.dt
    args.speed_scale = 0.5 if args.speed_scale is None else args.speed_scale
    load_cycle(args.cycle).scaled(args.speed_scale)


def validate(args):
    """Fail before starting anything on configuration errors (cycle, motors, strategy, bag)."""
    from ev_core.params import load_motor
    from ev_core.split import parse_strategy
    resolve_cycle(args)
    load_motor(args.front)
    load_motor(args.rear)
    parse_strategy(args.strategy)
    if not args.dt > 0:
        raise ValueError(f'--dt must be > 0, got {args.dt}')
    if args.topics and not args.record:
        raise ValueError('--topics needs --record DIR')
    if args.record:
        from ..recorder import check_topics
        if args.topics:
            check_topics(args.topics)
        if os.path.exists(args.record):
            raise OSError(f'{os.path.abspath(args.record)}: the bag directory exists already '
                          f'(rosbag2 bags are never overwritten)')


def main(args) -> int:
    from ev_core.report import loss_table

    from ..graph import LOOPBACK_ENV, Interrupted, graph_spec, run_composed, run_processes
    validate(args)
    o = options(args)
    graph_spec(o)                # a -p for a node the graph does not have: refused before any start
    if not args.network:
        os.environ.update(LOOPBACK_ENV)
    try:
        if args.processes:
            summary = run_processes(o, network=args.network, progress=not args.json, timeout_s=args.timeout)
        else:
            summary = run_composed(o, progress=not args.json, timeout_s=args.timeout)
    except Interrupted as exc:
        bag = f'; bag {o.record_dir} closed' if o.record_dir and os.path.isfile(os.path.join(o.record_dir, 'metadata.yaml')) else ''
        print(f'ev run: {exc}{bag}', file=sys.stderr)
        return 130
    if args.json:
        print_json(summary)
        return 0
    pl = summary.get('player', {})
    print(f"{args.cycle} x {args.speed_scale:g}, dt {args.dt:g} s, front {args.front}, rear {args.rear}, "
          f"{args.strategy}, {'processes' if args.processes else 'composed' if args.intra_process else 'composed (DDS delivery)'} {args.mode}: "
          f"{summary['duration_s']:.1f} s sim in {pl.get('wall_time_s', float('nan')):.2f} s wall "
          f"({pl.get('realtime_factor', float('nan')):.0f}x)")
    if args.mode == 'realtime' and 'period_p99_s' in pl:
        held = f", held {pl['holds']} times for {pl['held_s']:.2f} s (graph behind)" if pl.get('holds') else ''
        print(f"realtime: step period p99 {1e3 * pl['period_p99_s']:.3f} ms, jitter p99 "
              f"{1e3 * (pl.get('jitter_p99_s') or 0.0):.3f} ms, overruns {pl['overruns']} "
              f"({100 * pl['overrun_share']:.2f} %){held}")
    print(f"speed tracking: RMS {summary['tracking_rms_error_mps']:.4f} m/s, max {summary['tracking_max_error_mps']:.4f} m/s")
    from ev_core.report import fault_lines
    faults = fault_lines(summary.get('faults', []))
    if faults:
        print('faults: ' + '; '.join(faults))
    print(loss_table([summary], [args.strategy]))
    return 0

