"""loss_accountant: integrates energy per motor and component, battery loss and wheel work from
the motors' reported losses (the same bookkeeping as the offline engine); publishes a summary
each sim second and a final one, and writes the final summary JSON and a per-step CSV."""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.task import Future
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ev_core import closed_loop as CL
from ev_core.drivetrain import Drivetrain
from ev_core.engine import ENERGY_KEYS
from ev_msgs_py import contract as C
from ev_msgs_py import convert as X
from ev_msgs_py import intra
from ev_msgs_py.diagnostics import Diagnostics
from ev_msgs_py.node_main import run_node
from ev_msgs_py.params_ros import declare_section, float_param


_AVAILABLE = tuple(f'{w}_available' for w in C.WHEELS)


class LossAccountantNode(Node):
    def __init__(self, node_name: str = 'loss_accountant', **kwargs):
        super().__init__(node_name, **kwargs)
        battery = declare_section(self, 'battery', 'battery')
        vehicle = declare_section(self, 'vehicle', 'vehicle')
        front = declare_section(self, 'motor', 'pmsm1', prefix='front_motor')
        rear = declare_section(self, 'motor', 'pmsm2', prefix='rear_motor')
        inverter = declare_section(self, 'inverter', 'inverter')
        self.drives = Drivetrain.four_wheel(front, rear, inverter).drives
        self.radius_m = vehicle.wheel_radius_m
        ro = dict(read_only=True)
        self.summary_json = self.declare_parameter('summary_json', '', ParameterDescriptor(
            description='write the final summary JSON here', **ro)).value
        self.timeseries_csv = self.declare_parameter('timeseries_csv', '', ParameterDescriptor(
            description='write the per-step time series CSV here (flushed each summary period)', **ro)).value
        self.checkpoint_json = self.declare_parameter('checkpoint_json', '', ParameterDescriptor(
            description='incremental record of the energies, written each summary period '
                        '(default: <summary_json>.checkpoint.json if summary_json is set)', **ro)).value
        if not self.checkpoint_json and self.summary_json:
            self.checkpoint_json = self.summary_json + '.checkpoint.json'
        self.resume = self.declare_parameter('resume', False, ParameterDescriptor(
            description='start from checkpoint_json (and append to timeseries_csv) after a crash', **ro)).value
        self.period_s = float_param(self, 'summary_period_s', 1.0, 'summary period in sim time', 0.0, 1e6)
        self.missing_after_steps = 10     # a state this many steps and ...
        self.missing_after_s = 2.0        # ... this many wall seconds overdue will not come
        self.unheard_after_s = 30.0       # (for a motor not heard from since start: discovery can be slow)
        self.heard: set[str] = set()      # motors whose states this process has received
        self.t_start = time.monotonic()   # (a resumed accountant is patient for unheard_after_s:
                                          # its readers get the writers' history and repairs late)
        self.vcu_wall: dict[int, float] = {}
        self.meta = {k: self.declare_parameter(k, '', ParameterDescriptor(description=f'{k} label for the summary', **ro)).value
                     for k in ('cycle', 'strategy', 'front', 'rear')}
        self.core = CL.Accountant(battery, vehicle.wheel_radius_m)
        self.motors: dict[int, dict[str, dict[str, float]]] = {}
        self.vcu: dict[int, dict[str, float]] = {}
        self.last_ns = None
        self.last_end_ns = None
        self.end_ns = None
        self.next_summary_ns = None
        self.available = (1.0,) * 4
        self.silent: set[str] = set()
        self.timeouts_seen: set[tuple[str, float]] = set()
        self.loops: list[dict] = []
        self.loop_index = None
        self.loop_start: dict = {}
        self.csv_rows = 0
        self.done_future = Future()
        self.final: dict | None = None
        self._csv = None
        self.diag = Diagnostics(self)
        if self.resume:
            self.load_checkpoint()
        if self.timeseries_csv:
            os.makedirs(os.path.dirname(os.path.abspath(self.timeseries_csv)), exist_ok=True)
            if self.resume and os.path.exists(self.timeseries_csv):
                self._truncate_csv(self.csv_rows)
                self._csv_file = open(self.timeseries_csv, 'a', newline='')
                self._csv = csv.writer(self._csv_file)
            else:
                self._csv_file = open(self.timeseries_csv, 'w', newline='')
                self._csv = csv.writer(self._csv_file)
                self._csv.writerow(CSV_HEADER)
                self.csv_rows = 0
        self.pub_summary = self.create_publisher(DiagnosticArray, C.SUMMARY, C.LATCHED_QOS)
        g = self.diag.guard
        for w in C.WHEELS:
            t = C.motor_state_topic(w)
            intra.subscription(self, JointState, t, g(lambda m, w=w: self.on_motor(w, m), t), C.STEP_QOS)
        intra.subscription(self, JointState, C.VCU_STATUS, g(self.on_vcu, C.VCU_STATUS), C.STEP_QOS)
        self.create_subscription(Header, C.CYCLE_EVENT, g(self.on_event, C.CYCLE_EVENT), C.LATCHED_QOS)
        intra.subscription(self, Header, C.MOTOR_TIMEOUTS, g(self.on_motor_timeout, C.MOTOR_TIMEOUTS), C.STEP_QOS)
        self.create_timer(0.5, self.try_add)      # steps held for a silent motor go on after missing_after_s

    # --- inputs -------------------------------------------------------------------------
    def on_motor(self, wheel: str, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        vals = X.read_labelled(msg, C.MOTOR_FIELDS)
        if self.last_ns is not None and ns <= self.last_ns:
            return                                          # repeated step
        self.heard.add(wheel)
        self.motors.setdefault(ns, {}).setdefault(wheel, dict(zip(C.MOTOR_FIELDS, vals)))
        self.try_add()

    def on_vcu(self, msg: JointState):
        ns = X.stamp_ns(msg.header.stamp)
        vals = X.read_labelled(msg, C.VCU_FIELDS, allow_nan=('beta',))
        if self.last_ns is not None and ns <= self.last_ns:
            return
        v = dict(zip(C.VCU_FIELDS, vals))
        if not v['step_s'] > 0.0:
            raise X.ContractError(f"step_s = {v['step_s']} must be > 0")
        if ns not in self.vcu:
            self.vcu[ns] = v
            self.vcu_wall[ns] = time.monotonic()
        self.try_add()

    def on_motor_timeout(self, msg: Header):
        """The plant went on without a motor for a step: a fault in the summary (so a healthy
        motor that was only late, on a starved machine, does not change the numbers unseen)."""
        i, ns = X.read_motor_timeout(msg)
        t_s = ns / X.NS
        key = (C.WHEELS[i], t_s)
        if key not in self.timeouts_seen:
            self.timeouts_seen.add(key)
            self.record_fault(t_s, C.WHEELS[i], 'timed out', 'the plant went on without it for this step '
                              '(open-circuit drag, no DC power)')

    def on_event(self, msg: Header):
        if msg.frame_id == 'cycle_end':
            self.end_ns = X.stamp_ns(msg.stamp)
            self.try_add()

    # --- steps --------------------------------------------------------------------------
    def try_add(self):
        """Add complete steps in stamp order: the VCU status and the states of the motors it
        counts as available. A motor state still missing when a status ten steps later is in and
        two wall seconds have passed will not come (the plant went on without that motor): the
        motor counts as failed for that step. (Both conditions: a late-joining accountant gets
        each writer's history in a burst, so step order across topics says nothing then; and 30 s
        for a motor this process has not heard from yet, whose writer it may not have matched, and
        for every motor during the first 30 s of a resumed accountant, whose readers may get a
        sample only at the writer's next repair.)"""
        while self.vcu:
            ns = min(self.vcu)
            vcu = self.vcu[ns]
            states = self.motors.get(ns, {})
            avail = [vcu[k] > 0.5 for k in _AVAILABLE]
            missing = [w for w, a in zip(C.WHEELS, avail) if a and w not in states]
            if missing:
                horizon = ns + self.missing_after_steps * int(round(vcu['step_s'] * X.NS))
                settled = not self.resume or time.monotonic() - self.t_start > self.unheard_after_s
                wait_s = self.missing_after_s if settled and self.heard.issuperset(missing) else self.unheard_after_s
                if max(self.vcu) < horizon or time.monotonic() - self.vcu_wall[ns] < wait_s:
                    break
            self.add_step(ns, vcu, states, avail, missing)
        self.maybe_finish()

    def add_step(self, ns: int, vcu: dict, states: dict, avail: list[bool], missing: list[str]):
        del self.vcu[ns]
        self.vcu_wall.pop(ns, None)
        self.motors.pop(ns, None)
        dt = vcu['step_s']
        t_s = ns / X.NS
        if self.last_end_ns is not None and ns != self.last_end_ns:
            self.record_fault(t_s, 'accountant', 'gap', f'no record from {self.last_end_ns / X.NS:.2f} s to {t_s:.2f} s')
        for i, w in enumerate(C.WHEELS):
            was = self.available[i] > 0.5
            if was and not avail[i]:
                self.record_fault(t_s, w, 'failed', 'marked failed by the VCU (no answer); split over the others')
            elif avail[i] and not was:
                self.record_fault(t_s, w, 'recovered', 'answering again: back in the split')
                self.silent.discard(w)
            if w in missing and w not in self.silent:
                self.silent.add(w)
                self.record_fault(t_s, w, 'no state', 'no loss report for this step: counted as failed')
        self.available = tuple(float(a) for a in avail)
        motors = CL.step_motor_states(self.drives, C.WHEELS, avail, states, vcu['speed_mps'] / self.radius_m)
        self.start_loop_if_new(vcu['loop_index'], t_s)
        p = self.core.add(motors, vcu, dt)
        self.last_ns = ns
        nxt = ns + int(round(dt * X.NS))
        self.last_end_ns = nxt
        if self._csv:
            self._csv.writerow([repr(t_s), repr(dt)] + [repr(p[k]) for k in ENERGY_KEYS]
                               + [repr(vcu[k]) for k in C.VCU_FIELDS]
                               + [repr(motors[w][f]) for w in C.WHEELS for f in CSV_MOTOR_FIELDS])
            self.csv_rows += 1
        if self.next_summary_ns is None:
            self.next_summary_ns = ns + int(self.period_s * X.NS)
        if self.period_s > 0 and nxt >= self.next_summary_ns:
            while self.next_summary_ns <= nxt:
                self.next_summary_ns += int(self.period_s * X.NS)
            self.checkpoint()
            if self.pub_summary.get_subscription_count():    # built only for readers (the final one always)
                self.pub_summary.publish(X.summary_array(nxt, 'loss_accountant', self.summary_dict(), final=False))
        self.diag.step(ns, lambda: {'sim_time_s': t_s, 'steps': self.core.steps,
                                    'total_loss_j': self.core.energy_j['total_loss'],
                                    'faults': len(self.core.faults)})

    def record_fault(self, t_s: float, what: str, kind: str, detail: str):
        self.core.faults.append({'time_s': t_s, 'component': what, 'fault': kind, 'detail': detail})
        self.get_logger().error(f'fault at {t_s:.2f} s: {what} {kind}: {detail}')
        self.diag.error(f'{what} {kind}', f'{what} {kind} at {t_s:.2f} s')

    # --- per-loop results (several loops of the cycle in one run) ------------------------
    def start_loop_if_new(self, loop_index: float, t_s: float):
        if loop_index == self.loop_index:
            return
        if self.loop_index is not None:
            self.close_loop(t_s)
        self.loop_index = loop_index
        self.loop_start = {'time_s': t_s, 'energy_j': dict(self.core.energy_j), 'steps': self.core.steps}

    def close_loop(self, t_s: float):
        if self.loop_index is None:
            return
        e0 = self.loop_start['energy_j']
        self.loops.append({'loop': int(self.loop_index), 'start_s': self.loop_start['time_s'], 'end_s': t_s,
                           'steps': self.core.steps - self.loop_start['steps'],
                           'energy_j': {k: v - e0[k] for k, v in self.core.energy_j.items()},
                           'rss_mb': rss_mb()})
        self.loop_index = None

    # --- records ------------------------------------------------------------------------
    def summary_dict(self) -> dict:
        s = self.core.summary(**{k: v for k, v in self.meta.items() if v})
        s['loops'] = list(self.loops)
        return s

    def checkpoint(self):
        """The incremental record: CSV flushed, energies and counters in checkpoint_json."""
        if self._csv:
            self._csv_file.flush()
            os.fsync(self._csv_file.fileno())
        if not self.checkpoint_json:
            return
        state = {'last_ns': self.last_ns, 'last_end_ns': self.last_end_ns, 'csv_rows': self.csv_rows,
                 'available': list(self.available), 'silent': sorted(self.silent), 'loops': self.loops,
                 'loop_index': self.loop_index, 'loop_start': self.loop_start,
                 'next_summary_ns': self.next_summary_ns,
                 'core': {f.name: getattr(self.core, f.name) for f in dataclasses.fields(self.core) if f.name != 'battery'}}
        write_json_atomic(self.checkpoint_json, state)

    def load_checkpoint(self):
        try:
            with open(self.checkpoint_json) as f:
                state = json.load(f)
        except FileNotFoundError:
            self.get_logger().warning(f'resume: no checkpoint at {self.checkpoint_json!r}; starting afresh')
            return
        except (OSError, ValueError) as exc:
            raise ValueError(f'resume: cannot read checkpoint {self.checkpoint_json!r}: {exc}') from None
        for k, v in state['core'].items():
            setattr(self.core, k, v)
        self.last_ns, self.last_end_ns = state['last_ns'], state['last_end_ns']
        self.csv_rows, self.available = state['csv_rows'], tuple(state['available'])
        self.silent, self.loops = set(state['silent']), state['loops']
        self.loop_index, self.loop_start = state['loop_index'], state['loop_start']
        self.next_summary_ns = state['next_summary_ns']
        t = (self.last_end_ns or 0) / X.NS
        self.record_fault(t, 'accountant', 'restarted', f'resumed from {self.checkpoint_json} at {t:.2f} s')

    def _truncate_csv(self, rows: int):
        """Keep the header and the first ``rows`` rows (what the checkpoint counted)."""
        with open(self.timeseries_csv, newline='') as f:
            lines = f.readlines()[:rows + 1]
        with open(self.timeseries_csv, 'w', newline='') as f:
            f.writelines(lines)

    def maybe_finish(self):
        if self.end_ns is None or self.final is not None:
            return
        if self.last_end_ns is None or self.last_end_ns < self.end_ns:
            return
        self.write_final(complete=True)

    def write_final(self, complete: bool):
        self.close_loop((self.last_end_ns or 0) / X.NS)
        self.final = self.summary_dict()
        self.final['sim_end_s'] = (self.last_end_ns or 0) / X.NS
        self.final['complete'] = complete
        if self.summary_json:
            write_json_atomic(self.summary_json, self.final)
        self.checkpoint()
        self.close_csv()
        try:
            self.pub_summary.publish(X.summary_array(self.last_end_ns or 0, 'loss_accountant', self.final, final=True))
        except Exception:           # shutting down: the context may be gone; the files are written
            if complete:
                raise
        e = self.final['energy_j']
        self.get_logger().info(f"{'final' if complete else 'interrupted'}: total loss {e['total_loss'] / 1e3:.2f} kJ "
                               f"over {self.final['sim_end_s']:.1f} s, tracking RMS {self.final['tracking_rms_error_mps']:.4f} m/s")
        if not self.done_future.done():
            self.done_future.set_result(self.final)

    def close_csv(self):
        if self._csv:
            self._csv_file.close()
            self._csv = None

    def close(self):
        """On shutdown before the end of the cycle: write what there is, marked incomplete."""
        if self.final is None and self.last_ns is not None:
            try:
                self.write_final(complete=False)
            except Exception as exc:        # shutting down: say so, do not mask the shutdown
                print(f'loss_accountant: could not write the partial summary: {exc}', file=sys.stderr)
        self.close_csv()


CSV_MOTOR_FIELDS = ('torque_nm', 'speed_radps', 'dc_power_w')
CSV_HEADER = (['time_s', 'dt_s'] + [f'{k}_w' for k in ENERGY_KEYS] + list(C.VCU_FIELDS)
              + [f'{w}_{f}' for w in C.WHEELS for f in CSV_MOTOR_FIELDS])


def write_json_atomic(path: str, obj) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(obj, f, indent=2, allow_nan=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def rss_mb() -> float:
    """Resident memory of this process (MB), from /proc (0 where there is none)."""
    try:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0

def main(args=None):
    return run_node(LossAccountantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
