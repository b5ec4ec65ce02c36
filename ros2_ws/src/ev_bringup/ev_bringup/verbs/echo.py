"""ev echo: print the messages of a topic of a running graph as YAML (like ros2 topic echo)."""
from __future__ import annotations

DESCRIPTION = 'print the messages of a topic as YAML (like ros2 topic echo)'


def add_arguments(p):
    p.add_argument('topic', help="topic name, relative to --namespace (e.g. motors/fl/state) or absolute")
    p.add_argument('--namespace', default='', help='namespace of the graph (relative topic names resolve in it)')
    p.add_argument('--once', action='store_true', help='print one message and exit')
    p.add_argument('--count', type=int, default=0, help='print this many messages and exit (0: until Ctrl-C)')
    p.add_argument('--field', default='', help="print only this field: 'header.stamp', 'twist.twist.linear.x', "
                   "'position[2]', or a label of a labelled vector")
    p.add_argument('--labelled', action='store_true',
                   help='print a labelled vector (JointState of labels and values) as label: value pairs')
    p.add_argument('--wait', type=float, default=10.0, help='wait up to this many seconds for the topic (default 10)')
    p.add_argument('--timeout', type=float, default=None,
                   help='give up (exit 1) if no message has arrived after this many seconds')
    p.add_argument('--qos-depth', type=int, default=10, help='subscription history depth (default 10)')
    p.add_argument('--qos-reliability', choices=('auto', 'reliable', 'best_effort'), default='auto',
                   help='auto (default): reliable if every publisher is')
    p.add_argument('--qos-durability', choices=('auto', 'volatile', 'transient_local'), default='auto',
                   help='auto (default): transient local if every publisher is, so a latched topic gives its '
                   'last message at once; the graph\'s step topics are read volatile (the live stream, not '
                   'the history their writers keep for late-matched nodes)')
    p.add_argument('--network', action='store_true', help='discover beyond this machine (default: loopback only)')


def main(args) -> int:
    import sys
    import time

    from ..introspect import (Probe, contract_durability, labelled_view, matching_qos, message_class,
                              resolve_topic, select_field, to_yaml)
    count = 1 if args.once else max(0, args.count)
    topic = resolve_topic(args.topic, args.namespace)
    printed = 0
    try:
        with Probe('ev_echo', loopback=not args.network) as probe:
            cls = message_class(probe.topic_type(topic, args.wait))
            qos = matching_qos(probe.publisher_qos(topic), depth=args.qos_depth,
                               reliability=args.qos_reliability,
                               durability=contract_durability(topic) if args.qos_durability == 'auto'
                               else args.qos_durability)
            queue = []
            probe.subscribe(topic, cls, qos, queue.append)
            start = time.monotonic()
            while count == 0 or printed < count:
                if not queue:
                    if args.timeout is not None and printed == 0 and time.monotonic() - start > args.timeout:
                        print(f'ev echo: no message on {topic} within {args.timeout:g} s', file=sys.stderr)
                        return 1
                    probe.spin_once(0.1)
                    continue
                msg = queue.pop(0)
                if args.field:
                    msg = select_field(msg, args.field)
                if args.labelled:
                    msg = labelled_view(msg)
                sys.stdout.write(to_yaml(msg))
                sys.stdout.write('---\n')
                sys.stdout.flush()
                printed += 1
    except KeyboardInterrupt:
        pass
    except BrokenPipeError:      # | head
        return 0
    return 0
