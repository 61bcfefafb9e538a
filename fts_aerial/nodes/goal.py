"""``fts-goal X Y Z``: publish a goal gamma_d on /fts/goal from the ground station.

The goal goes out reliable and transient local; the command waits until the controller has
matched, publishes, waits until the controller acknowledged the sample, and exits 0. Non-finite
input is refused with a clear message (exit 2); no controller within ``--timeout`` gives exit 1.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Sequence

__all__ = ['finite_number', 'main']


def finite_number(text: str) -> float:
    """An argparse type: a finite float, else a usage error naming the text."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text!r} is not finite')
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-goal``."""
    p = argparse.ArgumentParser(prog='fts-goal', description='Send a goal position (world '
                                'frame, m) to the fts_aerial controller.')
    p.add_argument('x', type=finite_number)
    p.add_argument('y', type=finite_number)
    p.add_argument('z', type=finite_number)
    p.add_argument('--frame', default='world', help='frame id (the controller takes world)')
    p.add_argument('--timeout', type=float, default=10.0, help='seconds to wait for the '
                   'controller (default 10)')
    args = p.parse_args(argv)
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.duration import Duration

    from fts_aerial.nodes.clock import now_ns
    from fts_aerial.nodes.qos import topic_qos
    from msg_adapters.ros import goal_msg

    rclpy.init()
    node = rclpy.create_node('fts_goal', namespace='/fts')
    try:
        pub = node.create_publisher(PointStamped, '/fts/goal', topic_qos('/fts/goal'))
        deadline = time.monotonic() + args.timeout
        while not any(i.node_name == 'controller' for i in
                      node.get_subscriptions_info_by_topic('/fts/goal')):
            if time.monotonic() > deadline:
                print(f'fts-goal: no controller subscribed to /fts/goal within '
                      f'{args.timeout:.0f} s', file=sys.stderr)
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        pub.publish(goal_msg(now_ns(node), (args.x, args.y, args.z), args.frame))
        acked = pub.wait_for_all_acked(Duration(seconds=max(0.1, deadline - time.monotonic())))
        print(f'goal ({args.x:g}, {args.y:g}, {args.z:g}) m in {args.frame} '
              f'{"acknowledged by" if acked else "sent to"} '
              f'{pub.get_subscription_count()} subscriber(s)')
        return 0 if acked else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
