"""Real-time factor (sim s / wall s) of the ROS 2 graph on the halved UDDS, composed (one process,
EventsExecutor, intra-process delivery; and the same through DDS, --no-intra-process) and
--processes (one process per node), at 0.1 s and 0.01 s steps; and realtime mode
at 100 Hz (dt 0.01 s, factor 1), composed and --processes: the player's step period p99, jitter p99 and overrun share.

Runs that would take long are cut with max_steps (shown in the table): the 0.01 s cycle has 136 900
steps, several minutes of wall time. DDS stays on loopback, in a domain of its own (BENCH_DOMAIN_ID,
default 197).

    .venv/bin/python bench/bench_graph.py
"""
from __future__ import annotations

import json
import os
import resource
import sys
import tempfile
import time

os.environ.update(ROS_LOCALHOST_ONLY='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                  ROS_DOMAIN_ID=os.environ.get('BENCH_DOMAIN_ID', '197'))
os.environ.setdefault('AMENT_PREFIX_PATH', os.path.dirname(os.path.dirname(sys.executable)))

from ev_bringup.graph import GraphOptions, run_composed, run_processes  # noqa: E402

CASES = [   # (label, mode, dt, max_steps, intra-process delivery in composed mode)
    ('composed', 'composed', 0.1, 0, True),
    ('composed', 'composed', 0.01, 15000, True),
    ('composed, DDS', 'composed', 0.1, 0, False),      # ev run --no-intra-process
    ('processes', 'processes', 0.1, 3000, True),
    ('processes', 'processes', 0.01, 3000, True),
]


def cpu_s() -> float:
    """CPU time (user + system) of this process and of its reaped children (the --processes nodes)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def run(kind: str, o: GraphOptions) -> tuple[dict, float, float]:
    """(summary, wall s, CPU s) of one run, start-up included."""
    t0, c0 = time.perf_counter(), cpu_s()
    if kind == 'composed':
        s = run_composed(o, progress=False, timeout_s=600)
    else:
        s = run_processes(o, progress=False, timeout_s=600)
    return s, time.perf_counter() - t0, cpu_s() - c0


def main() -> int:
    rows = []
    for label, kind, dt, n, intra in CASES:
        s, wall, cpu = run(kind, GraphOptions(dt_s=dt, max_steps=n, intra_process=intra))
        pl = s['player']
        rows.append((label, dt, s['steps'], s['duration_s'], pl['wall_time_s'], pl['realtime_factor'],
                     s['duration_s'] / wall, cpu))
        print(f'  {label:14s} dt {dt:<5g} {s["steps"]:6d} steps: {pl["realtime_factor"]:6.1f}x', flush=True)

    tmp = tempfile.mkdtemp(prefix='bench_graph_')
    realtime = []
    for kind in ('composed', 'processes'):
        stats_path = os.path.join(tmp, f'player_stats_{kind}.json')
        rt = GraphOptions(dt_s=0.01, mode='realtime', realtime_factor=1.0, max_steps=2000, stats_json=stats_path)
        run(kind, rt)[0]
        with open(stats_path) as f:
            realtime.append((kind, json.load(f)))

    print()
    print('ev-drivetrain graph, halved UDDS (lockstep; RTF = sim s / wall s of the stepping; '
          '"incl. start" counts node start-up and discovery)')
    print(f'{"mode":14s} {"dt s":>6s} {"steps":>7s} {"sim s":>8s} {"wall s":>8s} {"RTF":>8s} {"incl. start":>12s} '
          f'{"CPU s":>7s} {"ms CPU/step":>12s}')
    for label, dt, steps, sim, w, rtf, rtf_all, cpu in rows:
        print(f'{label:14s} {dt:6g} {steps:7d} {sim:8.1f} {w:8.2f} {rtf:8.1f} {rtf_all:12.1f} {cpu:7.2f} '
              f'{1e3 * cpu / steps:12.3f}')
    print('(CPU s: all processes of the run, start-up included. On a shared VM both wall and CPU time per step '
          'vary by about 30 % from run to run; the ratios between rows are steadier)')
    print()
    for kind, st in realtime:
        print(f'realtime mode, {kind}, 100 Hz (dt 0.01 s, factor 1), {st["steps"]} steps = {st["sim_time_s"]:.1f} s '
              f'sim in {st["wall_time_s"]:.2f} s wall:')
        print(f'  step period mean {1e3 * st["period_mean_s"]:.3f} ms, p99 {1e3 * st["period_p99_s"]:.3f} ms; '
              f'jitter p99 {1e3 * st["jitter_p99_s"]:.3f} ms; overruns {st["overruns"]} '
              f'({100 * st["overrun_share"]:.2f} % of steps)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
