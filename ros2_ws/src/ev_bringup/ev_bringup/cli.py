"""The ``ev`` command: one verb per module in ev_bringup.verbs (ros2cli-style layout).

Each verb module has ``DESCRIPTION``, ``add_arguments(parser)`` and ``main(args) -> int``.
Verbs that need rclpy import it inside ``main`` so the offline verbs start fast.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys

VERBS = {
    'split': 'ev_bringup.verbs.split',
    'cycle': 'ev_bringup.verbs.cycle',
    'sweep': 'ev_bringup.verbs.sweep',
    'accel': 'ev_bringup.verbs.accel',
    'map': 'ev_bringup.verbs.map',
    'reproduce': 'ev_bringup.verbs.reproduce',
    'run': 'ev_bringup.verbs.run',
    'node': 'ev_bringup.verbs.node',
    'topics': 'ev_bringup.verbs.topics',
    'echo': 'ev_bringup.verbs.echo',
    'monitor': 'ev_bringup.verbs.monitor',
    'bag': 'ev_bringup.verbs.bag',
}


class CliError(Exception):
    """An error to print as one line and exit 2 with."""


def add_drivetrain_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('drivetrain parameters (built-in name or path to a ROS parameter YAML file)')
    g.add_argument('--front', default='pmsm1', help='front motors (default: pmsm1)')
    g.add_argument('--rear', default='pmsm2', help='rear motors (default: pmsm2)')
    g.add_argument('--inverter', default='inverter', help='inverter parameters (default: inverter)')
    g.add_argument('--vehicle', default='vehicle', help='vehicle parameters (default: vehicle)')
    g.add_argument('--battery', default='battery', help='battery parameters (default: battery)')


def load_drivetrain(args):
    from ev_core.drivetrain import Drivetrain
    from ev_core.params import load_battery, load_inverter, load_motor, load_vehicle
    inv = load_inverter(args.inverter)
    return (Drivetrain.four_wheel(load_motor(args.front), load_motor(args.rear), inv),
            load_vehicle(args.vehicle), load_battery(args.battery))


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=True)
    sys.stdout.write('\n')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='ev', description='ev-drivetrain: 4WD EV drivetrain simulation and ROS 2 graph')
    sub = parser.add_subparsers(dest='verb', metavar='VERB')
    sub.required = True
    for name, modname in VERBS.items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.DESCRIPTION, description=mod.DESCRIPTION)
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


def main(argv=None) -> int:
    import os
    # A venv install (make) has the ament index in the venv prefix; a sourced Jazzy install has it set.
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
    from ev_core.cycles import CycleError
    from ev_core.params import ParameterError
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except (CliError, ParameterError, CycleError, ValueError, OSError, LookupError, RuntimeError, TimeoutError) as exc:
        print(f'ev {args.verb}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
