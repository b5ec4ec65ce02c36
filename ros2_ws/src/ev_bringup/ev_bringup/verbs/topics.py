"""ev topics: the topics of a running graph with their types (like ros2 topic list -t)."""
from __future__ import annotations

DESCRIPTION = 'list the topics of a running graph (like ros2 topic list -t)'


def add_arguments(p):
    p.add_argument('--namespace', default='', help='only the graph in this namespace (default: all topics)')
    p.add_argument('-t', '--show-types', action='store_true', help='print each topic\'s type')
    p.add_argument('-a', '--all', action='store_true', help='include /parameter_events and /rosout')
    p.add_argument('--wait', type=float, default=3.0,
                   help='wait up to this many seconds for discovery to settle (default 3)')
    p.add_argument('--network', action='store_true', help='discover beyond this machine (default: loopback only)')


def main(args) -> int:
    import sys

    from ..introspect import INFRA_TOPICS, Probe, in_namespace
    with Probe('ev_topics', loopback=not args.network) as probe:
        found = probe.discover(args.wait, namespace=args.namespace)
    names = sorted(t for t in found if in_namespace(t, args.namespace) and (args.all or t not in INFRA_TOPICS))
    if not names:
        print('ev topics: no topics found (is a graph running in this ROS_DOMAIN_ID?)', file=sys.stderr)
        return 1
    for t in names:
        print(f'{t} [{", ".join(found[t])}]' if args.show_types else t)
    return 0
