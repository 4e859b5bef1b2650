"""Wait until the ROS graph holds enough publishers and subscribers per topic; exit 0, or 1 on
timeout.

    python bench/reliability/graph_wait.py --subscribers /landmarks/measured=2 --publishers
    /landmarks/filtered=1

Run where (in whichever network namespace) the nodes must be seen:
``bench/reliability/pipeline.py`` starts it beside the evaluator so that the publisher starts only
once the whole pipeline is discovered.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy


def _counts(items: list[str]) -> dict[str, int]:
    return {item.rsplit("=", 1)[0]: int(item.rsplit("=", 1)[1]) for item in items}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subscribers", nargs="*", default=[], metavar="TOPIC=N")
    parser.add_argument("--publishers", nargs="*", default=[], metavar="TOPIC=N")
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()
    subscribers, publishers = _counts(args.subscribers), _counts(args.publishers)
    rclpy.init()
    node = rclpy.create_node("face_filter_graph_wait")
    deadline = time.monotonic() + args.timeout
    try:
        while time.monotonic() < deadline:
            missing = [
                f"{t} subscribers {node.count_subscribers(t)}/{n}"
                for t, n in subscribers.items()
                if node.count_subscribers(t) < n
            ]
            missing += [
                f"{t} publishers {node.count_publishers(t)}/{n}"
                for t, n in publishers.items()
                if node.count_publishers(t) < n
            ]
            if not missing:
                return 0
            rclpy.spin_once(node, timeout_sec=0.05)
        print(f"timed out after {args.timeout} s: {'; '.join(missing)}")
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
