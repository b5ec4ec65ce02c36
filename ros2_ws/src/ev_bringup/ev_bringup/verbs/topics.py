"""ev topics: the topics of a running graph with their types (like ros2 topic list -t)."""
from __future__ import annotations

DESCRIPTION = 'list the topics of a running graph (like ros2 topic list -t)'


def add_arguments(p):
    p.add_argument('--namespace', default='', help='only the graph in this namespace (default: all topics)')
    p.add_argument('-t', '--show-types', action='store_true', help='print each topic\'s type')
    p.add_argument('-a', '--all', action='store_true', help='include /parameter_events and /rosout')
    p.add_argument('--wait', type=float, default=5.0,
                   help='wait up to this many seconds for the graph to be discovered (default 5); the list is '
                   'printed as soon as it has been unchanged for --settle seconds')
    p.add_argument('--settle', type=float, default=1.0, help='seconds without change that end discovery (default 1)')
    p.add_argument('--network', action='store_true', help='discover beyond this machine (default: loopback only)')


def main(args) -> int:
    import sys

    from ..introspect import INFRA_TOPICS, Probe, in_namespace
    with Probe('ev_topics', loopback=not args.network) as probe:
        found = probe.discover(args.wait, namespace=args.namespace, settle_s=args.settle)
    names = sorted(t for t in found if (t in INFRA_TOPICS and args.all)
                   or (t not in INFRA_TOPICS and in_namespace(t, args.namespace)))
    if not names:
        print('ev topics: no topics found (is a graph running in this ROS_DOMAIN_ID?)', file=sys.stderr)
        return 1
    for t in names:
        print(f'{t} [{", ".join(found[t])}]' if args.show_types else t)
    return 0
