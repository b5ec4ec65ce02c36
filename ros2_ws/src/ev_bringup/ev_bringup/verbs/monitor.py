"""ev monitor: a live terminal dashboard of a running graph.

Per motor torque, speed, loss by component and efficiency (motors/<w>/state); battery voltage,
current, power and SOC (battery); cumulative energy by component (loss/summary); split ratio and
tracking error (vcu/status); sim time (clock); each node's diagnostics (diagnostics). A motor,
battery or VCU row whose newest message is more than 1 s (or two steps) of sim time behind the clock is marked
``STALE (last at T s)`` (a silent or failed node while the rest goes on); the header says ``NO NEW
DATA FOR N s`` when no step message has come for 3 s (wall) before the cycle ended.

The monitor only samples: step topics are subscribed best effort, volatile, keep-last 1 (a
reliable writer never waits for it nor resends to it) and read by taking the newest message once
per frame, without an executor, so a lockstep graph runs exactly as without it. Topics are
subscribed as their publishers appear; loss/summary and cycle/event get QoS matched to their
publishers (reliable transient local: a finished graph still shows its final summary).

On a terminal the frame is redrawn in place (cursor home, each line overwritten and cleared to its
end, the rest of the screen cleared): no full-screen clear per frame, so no flicker. Ctrl-C or q
quits with exit code 0 and the terminal restored. ``--once`` (or stdout not a terminal) prints
plain-text snapshots.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time

DESCRIPTION = 'live terminal dashboard of a running graph (motors, battery, energy, split, diagnostics)'

DIAG_TOPIC = 'diagnostics'
STALE_SIM_S = 1.0       # a step topic whose newest stamp is this far (or 2 steps) behind sim time: STALE
STALE_WALL_S = 3.0      # no step message for this long (wall) while the cycle runs: said in the header
STEP_KEYS = ('motor_fl', 'motor_fr', 'motor_rl', 'motor_rr', 'battery', 'vcu', 'clock')
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def add_arguments(p):
    p.add_argument('--namespace', default='', help='namespace of the graph to watch')
    p.add_argument('--rate', type=float, default=5.0, help='screen refreshes per second (default 5)')
    p.add_argument('--once', action='store_true',
                   help='print one plain-text snapshot once every panel has data (or --wait has passed) and exit')
    p.add_argument('--wait', type=float, default=15.0,
                   help='--once: wait up to this many seconds for the graph\'s data (default 15)')
    p.add_argument('--network', action='store_true', help='discover beyond this machine (default: loopback only)')


# ---------------------------------------------------------------------------------- data
class Dashboard:
    """What the monitor subscribes to, the newest sample of each topic, and the rendered lines."""

    def __init__(self, probe, namespace: str):
        from ev_msgs_py import contract as C
        from ..introspect import normalise_namespace, resolve_topic
        self.C = C
        self.probe = probe
        self.namespace = normalise_namespace(namespace)
        self.wheels = C.WHEELS
        rel = {**{f'motor_{w}': C.motor_state_topic(w) for w in C.WHEELS}, 'battery': C.BATTERY,
               'vcu': C.VCU_STATUS, 'clock': C.CLOCK, 'summary': C.SUMMARY, 'event': C.CYCLE_EVENT,
               'diagnostics': DIAG_TOPIC}
        self.topics = {k: resolve_topic(t, namespace) for k, t in rel.items()}
        self.depth = {'diagnostics': 100}
        self.latched = {'summary', 'event'}     # their last message matters: QoS matched (transient local)
        self.subs: dict[str, object] = {}
        self.latest: dict[str, object] = {}
        self.diag: dict[str, tuple[int, str]] = {}
        self.taken = 0
        self.diag_publishers = 0
        self.rtf = None
        self._rtf_ref = None     # (wall, sim) some seconds ago
        self.last_step_wall = None      # monotonic time of the newest step-topic message

    def connect(self):
        """Subscribe to each topic whose publishers are discovered (QoS matched to them)."""
        from ..introspect import matching_qos, message_class, sampling_qos
        for key, topic in self.topics.items():
            if key in self.subs:
                continue
            infos = self.probe.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            cls = message_class(infos[0].topic_type)
            depth = self.depth.get(key, 1)
            qos = (matching_qos([i.qos_profile for i in infos], depth=depth) if key in self.latched
                   else sampling_qos(depth))
            self.subs[key] = self.probe.subscribe(topic, cls, qos)
            if key == 'diagnostics':
                self.diag_publishers = len(infos)

    def sample(self):
        from ..introspect import take_all
        for key, sub in self.subs.items():
            self.ingest(key, take_all(sub, limit=self.depth.get(key, 1) + 1))
        self.tick()

    def ingest(self, key: str, msgs: list):
        """The messages just taken from topic ``key`` (oldest first)."""
        if not msgs:
            return
        self.taken += len(msgs)
        self.latest[key] = msgs[-1]
        if key in STEP_KEYS:
            self.last_step_wall = time.monotonic()
        if key == 'diagnostics':
            for arr in msgs:
                for st in arr.status:
                    lvl = st.level
                    lvl = lvl[0] if isinstance(lvl, (bytes, bytearray)) and lvl else int(lvl or 0)
                    self.diag[st.name] = (lvl, st.message)

    def tick(self):
        """Sim seconds per wall second, over about one wall second."""
        t = self.sim_time()
        now = time.monotonic()
        if t is not None:
            if self._rtf_ref is None or t < self._rtf_ref[1]:
                self._rtf_ref = (now, t)
            elif now - self._rtf_ref[0] >= 1.0:
                self.rtf = (t - self._rtf_ref[1]) / (now - self._rtf_ref[0])
                self._rtf_ref = (now, t)

    def ready(self) -> bool:
        """Every panel has data: motors, battery, VCU, clock; the summary and a status from every
        diagnostics publisher if the graph has them."""
        need = [f'motor_{w}' for w in self.wheels] + ['battery', 'vcu', 'clock']
        need += [k for k in ('summary',) if k in self.subs]
        return all(k in self.latest for k in need) and len(self.diag) >= self.diag_publishers

    def sim_time(self):
        from ..introspect import stamp_s
        if 'clock' in self.latest:
            return stamp_s(self.latest['clock'].clock)
        if 'battery' in self.latest:
            return stamp_s(self.latest['battery'].header.stamp)
        return None

    # ----- rendering
    def _labelled(self, key, labels):
        from ..introspect import labelled_pairs
        msg = self.latest.get(key)
        pairs = labelled_pairs(msg) if msg is not None else None
        return {k: pairs.get(k, math.nan) for k in labels} if pairs else None

    def lines(self, rate_hz: float) -> list[str]:
        C = self.C
        t = self.sim_time()
        head = f'ev monitor  graph {self.namespace or "/"}'
        head += f'   sim time {t:9.2f} s' if t is not None else '   sim time      -   '
        if self.rtf is not None:
            head += f' ({self.rtf:6.1f}x real time)'
        head += f'   refresh {rate_hz:g} Hz   Ctrl-C quits'
        ev = self.latest.get('event')
        ended = ev is not None and ev.frame_id == 'cycle_end'
        quiet = None if self.last_step_wall is None else time.monotonic() - self.last_step_wall
        if not ended and quiet is not None and quiet > STALE_WALL_S:
            head += f'   NO NEW DATA FOR {quiet:.0f} s'
        out = [head]
        if ended:
            from ..introspect import stamp_s
            out.append(f'cycle ended at sim time {stamp_s(ev.stamp):.2f} s')
        elif not self.subs:
            out.append(f'waiting for a graph in namespace {self.namespace or "/"} '
                       f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}) ...')
        else:
            out.append('')
        # motors
        out.append(f'{"":5}{"torque":>9}{"speed":>9} | {"PMSM loss W":<30} | {"inverter loss W":<30} | '
                   f'{"loss":>7}{"effi-":>8}')
        out.append(f'{"motor":<5}{"N m":>9}{"rad/s":>9} | {"copper":>10}{"iron":>10}{"friction":>10} | '
                   f'{"conduction":>10}{"dead time":>10}{"switching":>10} | {"W":>7}{"ciency":>8}')
        tot = {'torque': 0.0, 'loss': 0.0, 'comp': [0.0] * 6, 'n': 0}
        comps = ('pmsm_copper_w', 'pmsm_iron_w', 'pmsm_friction_w',
                 'inverter_conduction_w', 'inverter_dead_time_w', 'inverter_switching_w')

        def row(name, torque, speed, c, loss, eff):
            return (f'{name:<5}{torque:9.2f}{speed:>9} | {c[0]:10.1f}{c[1]:10.1f}{c[2]:10.1f} | '
                    f'{c[3]:10.1f}{c[4]:10.1f}{c[5]:10.1f} | {loss:7.1f} {eff:>7}')
        v = self._labelled('vcu', C.VCU_FIELDS)
        vcu = v or {}
        step = vcu.get('step_s', 0.0)
        stale_s = max(STALE_SIM_S, 2.0 * step) if math.isfinite(step) else STALE_SIM_S   # long steps lag more
        for w in self.wheels:
            m = self._labelled(f'motor_{w}', C.MOTOR_FIELDS)
            failed = vcu.get(f'{w}_available', 1.0) < 0.5      # the VCU has taken it out of the split
            if m is None:
                out.append(f'{w:<5}{"no data yet":>18}' + ('  UNAVAILABLE (VCU)' if failed else ''))
                continue
            c = [m[k] for k in comps]
            loss = sum(c)
            tot['torque'] += m['torque_nm']
            tot['loss'] += loss
            tot['comp'] = [a + b for a, b in zip(tot['comp'], c)]
            tot['n'] += 1
            flag = '  UNAVAILABLE' if m.get('available', 1.0) < 0.5 else ('  UNAVAILABLE (VCU)' if failed else '')
            flag += '  V-LIMIT' if m.get('voltage_limit_exceeded', 0.0) >= 0.5 else ''
            flag += self._stale(f'motor_{w}', t, stale_s)
            out.append(row(w, m['torque_nm'], f'{m["speed_radps"]:.2f}', c, loss, _pct(m['efficiency'])) + flag)
        if tot['n']:
            out.append(row('all', tot['torque'], '', tot['comp'], tot['loss'], ''))
        out.append('')
        # battery
        b = self.latest.get('battery')
        if b is None:
            out.append('battery  no data yet')
        else:
            power = b.voltage * -b.current
            state = 'discharging' if power > 0 else ('charging: regeneration' if power < 0 else 'idle')
            out.append(f'battery  voltage {b.voltage:7.2f} V   current {b.current:8.2f} A   power {power / 1e3:8.3f} kW '
                       f'({state})   SOC {b.percentage:.5f}' + self._stale('battery', t, stale_s))
        # split and tracking
        if v is None:
            out.append('split    no data yet')
        else:
            out.append(f'split    beta {v["beta"]:6.3f}   wheel torque {v["wheel_torque_nm"]:8.2f} N m   '
                       f'motor demand {v["motor_demand_nm"]:8.2f} N m   friction brake {v["friction_brake_nm"]:7.2f} N m'
                       + self._stale('vcu', t, stale_s))
            out.append(f'tracking speed {v["speed_mps"]:7.3f} m/s   reference {v["speed_reference_mps"]:7.3f} m/s   '
                       f'error {v["tracking_error_mps"]:+.4f} m/s')
        out.append('')
        out.extend(self._energy_lines())
        out.append('')
        out.extend(self._diag_lines())
        return [ln.rstrip() for ln in out]

    def _stale(self, key: str, sim_now, limit_s: float) -> str:
        """'  STALE (last at X s)' when the newest message of a step topic is more than
        ``limit_s`` behind sim time (a silent or failed node while the rest goes on)."""
        header = getattr(self.latest.get(key), 'header', None)
        if sim_now is None or header is None:
            return ''
        from ..introspect import stamp_s
        last = stamp_s(header.stamp)
        return f'  STALE (last at {last:.2f} s)' if sim_now - last > limit_s else ''

    def _energy_lines(self) -> list[str]:
        arr = self.latest.get('summary')
        if arr is None or not arr.status:
            return ['energy   no loss/summary yet (published every 1 s of sim time)']
        from ..introspect import stamp_s
        st = arr.status[0]
        kv = {k.key: k.value for k in st.values}

        def kj(key):
            try:
                return f'{float(kv["energy_j." + key]) / 1e3:9.3f}'
            except (KeyError, ValueError):
                return f'{"-":>9}'
        return [f'energy kJ at sim time {stamp_s(arr.header.stamp):.1f} s ({st.message})',
                f'  PMSM      copper {kj("pmsm_copper")}   iron {kj("pmsm_iron")}   friction {kj("pmsm_friction")}'
                f'   total {kj("pmsm_total")}',
                f'  inverter  conduction {kj("inverter_conduction")}   dead time {kj("inverter_dead_time")}'
                f'   switching {kj("inverter_switching")}   total {kj("inverter_total")}',
                f'  battery   ohmic {kj("battery")}   total loss {kj("total_loss")}',
                f'  wheel work {kj("wheel_work")}   drawn from the battery {kj("battery_chemical")}'
                f'   friction brake {kj("friction_brake")}',
                f'  faults    {_faults(kv.get("faults"))}']

    def _diag_lines(self) -> list[str]:
        if not self.diag:
            return ['diagnostics  no diagnostics yet']
        out = ['diagnostics']
        width = max(len(n) for n in self.diag)
        for name in sorted(self.diag):
            lvl, msg = self.diag[name]
            out.append(f'  {LEVELS.get(lvl, str(lvl)):<5} {name:<{width}}  {msg}')
        return out


def _faults(text) -> str:
    """The summary's faults (a JSON array) grouped by drive and kind, or 'none'."""
    import json
    from ev_core.report import fault_lines
    try:
        faults = json.loads(text) if text else []
        lines = fault_lines(faults)
    except (ValueError, TypeError, KeyError):
        return f'(unreadable: {text[:60]!r})'
    return '; '.join(lines) if lines else 'none'


def _pct(x) -> str:
    return f'{100 * x:.1f} %' if math.isfinite(x) else '-'


# ---------------------------------------------------------------------------------- terminal
class Terminal:
    """Alternate screen, hidden cursor, no echo (keys do not scribble on the dashboard); restored
    on exit whatever happens."""
    ENTER = '\x1b[?1049h\x1b[?25l\x1b[H\x1b[2J'
    LEAVE = '\x1b[?25h\x1b[?1049l'

    def __init__(self, out, inp):
        self.out, self.inp = out, inp
        self.saved = None

    def __enter__(self):
        if self.inp is not None and self.inp.isatty():
            import termios
            fd = self.inp.fileno()
            self.saved = termios.tcgetattr(fd)
            new = termios.tcgetattr(fd)
            new[3] &= ~(termios.ECHO | termios.ICANON)      # keep ISIG: Ctrl-C is SIGINT
            new[6][termios.VMIN], new[6][termios.VTIME] = 0, 0
            termios.tcsetattr(fd, termios.TCSANOW, new)
        self.out.write(self.ENTER)
        self.out.flush()
        return self

    def __exit__(self, *exc):
        try:
            self.out.write(self.LEAVE)
            self.out.flush()
        finally:
            if self.saved is not None:
                import termios
                termios.tcsetattr(self.inp.fileno(), termios.TCSADRAIN, self.saved)
        return False

    def draw(self, lines: list[str]):
        import shutil
        cols, rows = shutil.get_terminal_size((120, 40))
        lines = lines[:max(1, rows - 1)]
        frame = '\x1b[H' + ''.join(f'{ln[:cols - 1]}\x1b[K\n' for ln in lines) + '\x1b[J'
        self.out.write(frame)
        self.out.flush()

    def wait_key(self, timeout_s: float) -> str:
        """Sleep until the next frame; returns a key pressed meanwhile ('' if none)."""
        if self.saved is None:
            time.sleep(max(0.0, timeout_s))
            return ''
        import select
        r, _, _ = select.select([self.inp], [], [], max(0.0, timeout_s))
        return os.read(self.inp.fileno(), 32).decode(errors='replace') if r else ''


def _sigterm(_signum, _frame):
    raise KeyboardInterrupt


def main(args) -> int:
    from ..introspect import Probe
    if not args.rate > 0:
        raise ValueError(f'--rate must be > 0, got {args.rate}')
    period = 1.0 / args.rate
    interactive = sys.stdout.isatty() and not args.once
    old_term = signal.signal(signal.SIGTERM, _sigterm)
    try:
        with Probe('ev_monitor', loopback=not args.network) as probe:
            dash = Dashboard(probe, args.namespace)
            if args.once:
                end = time.monotonic() + args.wait
                while True:
                    dash.connect()
                    dash.sample()
                    if dash.ready() or time.monotonic() >= end:
                        break
                    time.sleep(min(period, 0.1))    # sampling poll (bounded by --wait)
                if not dash.latest:
                    print(f'ev monitor: no data from a graph in namespace {dash.namespace or "/"} within '
                          f'{args.wait:g} s', file=sys.stderr)
                    return 1
                print('\n'.join(dash.lines(args.rate)))
                return 0
            if not interactive:
                while True:          # plain snapshots, one per period, separated by ---
                    t0 = time.monotonic()
                    dash.connect()
                    dash.sample()
                    print('\n'.join(dash.lines(args.rate)) + '\n---', flush=True)
                    time.sleep(max(0.0, period - (time.monotonic() - t0)))
            with Terminal(sys.stdout, sys.stdin if sys.stdin.isatty() else None) as term:
                next_t = time.monotonic()
                while True:
                    dash.connect()
                    dash.sample()
                    term.draw(dash.lines(args.rate))
                    next_t += period
                    now = time.monotonic()
                    if next_t < now:
                        next_t = now
                    if term.wait_key(next_t - now).lower().startswith('q'):
                        break
    except KeyboardInterrupt:
        pass
    except BrokenPipeError:
        pass
    finally:
        signal.signal(signal.SIGTERM, old_term)
    return 0
