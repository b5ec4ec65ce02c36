"""ev bag: record a running graph, show a bag's contents, recompute its loss report (rosbag2 bags)."""
from __future__ import annotations

import os
import sys

from ..cli import print_json

DESCRIPTION = 'rosbag2 bags of the graph: record, info, report'


def add_arguments(p):
    sub = p.add_subparsers(dest='bag_verb', metavar='{record,info,report}')
    sub.required = True
    r = sub.add_parser('record', help='record a running graph until its cycle ends (or Ctrl-C/SIGTERM)')
    r.add_argument('dir', help='bag directory to create (must not exist)')
    r.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='bag storage (default mcap)')
    r.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                   help='graph topics to record (relative names; default every topic of the graph)')
    r.add_argument('--namespace', default='', help='namespace of the graph to record')
    r.add_argument('--no-stop', action='store_true', help='keep recording after the cycle_end event')
    r.add_argument('--network', action='store_true', help='allow DDS discovery beyond this machine')
    r.add_argument('--json', action='store_true', help='print the result as one JSON object')
    i = sub.add_parser('info', help="storage, duration, start/end, message count per topic (like 'ros2 bag info')")
    i.add_argument('dir')
    i.add_argument('--json', action='store_true', help='print the info as one JSON object')
    rp = sub.add_parser('report', help='energy by component recomputed from the recorded motor states')
    rp.add_argument('dir')
    rp.add_argument('--battery', default='battery', help='battery parameters of the run (default battery)')
    rp.add_argument('--vehicle', default='vehicle', help='vehicle parameters of the run (default vehicle)')
    rp.add_argument('--front', help="front motors of the run, for a failed drive's drag (default: the recorded summary's, else pmsm1)")
    rp.add_argument('--rear', help="rear motors of the run (default: the recorded summary's, else pmsm2)")
    rp.add_argument('--inverter', default='inverter', help='inverter parameters of the run (default inverter)')
    rp.add_argument('--json', action='store_true', help="print the summary (the accountant's keys) as JSON")


def main(args) -> int:
    from .. import bag_tools as B
    if args.bag_verb == 'info':
        info = B.bag_info(args.dir)
        print_json(info) if args.json else print(B.format_info(info))
        return 0
    if args.bag_verb == 'report':
        from ev_core.report import loss_table
        s = B.bag_report(args.dir, args.battery, args.vehicle, args.front, args.rear, args.inverter)
        if args.json:
            print_json(s)
            return 0
        print(f"{args.dir}: {s['steps']} steps, {s['duration_s']:.1f} s sim, {s['distance_m'] / 1e3:.3f} km"
              + (f", {s['incomplete_steps']} incomplete steps left out" if s.get('incomplete_steps') else ''))
        print(f"speed tracking: RMS {s['tracking_rms_error_mps']:.4f} m/s, max {s['tracking_max_error_mps']:.4f} m/s")
        print(loss_table([s], [s.get('strategy', 'bag')]))
        return 0
    from ..graph import LOOPBACK_ENV
    if not args.network:
        os.environ.update(LOOPBACK_ENV)
    if not args.json:
        print(f'recording to {os.path.abspath(args.dir)} ({args.storage}); Ctrl-C stops', file=sys.stderr)
    res = B.record(args.dir, args.storage, args.topics, args.namespace, stop_at_cycle_end=not args.no_stop)
    if args.json:
        print_json(res)
    else:
        total = sum(res['message_count'].values())
        how = 'interrupted' if res['interrupted'] else 'cycle end'
        print(f"{res['path']}: {total} messages on {sum(1 for v in res['message_count'].values() if v)} topics ({how})")
    return 0                   # Ctrl-C is how a recorder is normally stopped (as ros2 bag record)
