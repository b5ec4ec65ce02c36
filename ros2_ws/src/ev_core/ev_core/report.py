"""Plain-text tables of cycle summaries (shared by ev cycle, ev run and ev bag report)."""
from __future__ import annotations

from typing import Mapping, Sequence

ROWS = (
    ('PMSM copper', 'pmsm_copper'), ('PMSM iron', 'pmsm_iron'), ('PMSM friction', 'pmsm_friction'),
    ('PMSM total', 'pmsm_total'),
    ('Inverter conduction', 'inverter_conduction'), ('Inverter dead time', 'inverter_dead_time'),
    ('Inverter switching', 'inverter_switching'), ('Inverter total', 'inverter_total'),
    ('Battery ohmic', 'battery'), ('Total drivetrain loss', 'total_loss'),
    ('Wheel work (motors)', 'wheel_work'), ('Battery chemical', 'battery_chemical'),
    ('Friction brake', 'friction_brake'),
)


def loss_table(summaries: Sequence[Mapping], labels: Sequence[str] | None = None) -> str:
    """Energy by component in kJ (and share of the total loss), one column per summary."""
    labels = list(labels or [s.get('strategy', '?') for s in summaries])
    width = max(12, *(len(x) + 2 for x in labels))
    head = f"{'energy [kJ]':<24}" + ''.join(f'{x:>{width}}' for x in labels)
    lines = [head, '-' * len(head)]
    for title, key in ROWS:
        cells = ''
        for s in summaries:
            e = s['energy_j']
            share = f" ({100 * e[key] / e['total_loss']:4.1f}%)" if key in ('pmsm_total', 'inverter_total', 'battery') and e['total_loss'] else ''
            cells += f"{e[key] / 1e3 + 0.0:>{width - len(share)}.2f}{share}"
        lines.append(f'{title:<24}{cells}')
    lines.append(f"{'mean beta (front share)':<24}" + ''.join(f"{s.get('mean_beta', float('nan')):>{width}.3f}" for s in summaries))
    lines.append(f"{'balance residual [J]':<24}" + ''.join(f"{s.get('balance_residual_j', 0.0):>{width}.2e}" for s in summaries))
    return '\n'.join(lines)


def fault_lines(faults: list[dict]) -> list[str]:
    """The summary's faults, one entry per component and kind in order of first sim time:
    'rl timed out x3 (122.50-122.70 s)', 'rl failed at 122.80 s'."""
    groups: dict[tuple[str, str], list[float]] = {}
    for f in sorted(faults, key=lambda f: f['time_s']):
        groups.setdefault((f['component'], f['fault']), []).append(f['time_s'])
    out = []
    for (what, kind), ts in groups.items():
        out.append(f'{what} {kind} at {ts[0]:.2f} s' if len(ts) == 1
                   else f'{what} {kind} x{len(ts)} ({ts[0]:.2f}-{ts[-1]:.2f} s)')
    return out
