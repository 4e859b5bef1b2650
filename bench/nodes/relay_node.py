"""Pass-through relay: ``landmarks/measured`` → ``landmarks/filtered``, the node benchmarks'
baseline.

It is the filter node with the filter taken out: the same QoS parameters (``qos_reliability``,
``qos_depth``: reliable, KEEP_LAST 100 by default), the same topics, the same executor and ``main``
(:func:`face_filter.nodes.common.run_node`, a ``SingleThreadedExecutor``), and by default the same
message path: rclpy deserializes each PointCloud2 into a Python message and the relay publishes
that message object, which rclpy serializes again. So relay vs filter node isolates what the filter
node adds on top of any Python node that touches the message: decoding the cloud into numpy,
the tracker step, encoding the estimate (x, y, z + 3 variances: 1296 data bytes against the
measurement's 648, a cost the filter pays and the relay does not), and its bookkeeping.

``raw:=true`` forwards the serialized bytes instead (no deserialize/serialize), and ``drain:=true``
also takes the messages already queued behind each callback, as the filter node does
(:func:`face_filter.nodes.common.drain_queued`): together, a lower bound for a Python hop,
reported for reference, not the baseline (the filter node cannot avoid decoding).

    .venv/bin/python -m bench.nodes.relay_node --ros-args -r __ns:=/relay [-p raw:=true]
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from face_filter.nodes.common import (
    ParamSpec,
    create_draining_subscription,
    declare_all,
    landmark_qos,
    qos_specs,
    run_node,
)

RELAY_SPECS = (
    ParamSpec(
        "raw",
        False,
        "Forward serialized bytes (no deserialize/serialize) instead of messages",
        read_only=True,
    ),
    ParamSpec(
        "drain",
        False,
        "Also take the messages already queued behind each callback",
        read_only=True,
    ),
    *qos_specs("landmarks/measured and landmarks/filtered"),
)


class RelayNode(Node):
    """Republishes every ``landmarks/measured`` message unchanged on ``landmarks/filtered``."""

    def __init__(self, node_name: str = "relay_node", **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.params = declare_all(self, RELAY_SPECS)
        qos = landmark_qos(self.params["qos_reliability"], self.params["qos_depth"])
        self.received = 0
        self.out_pub = self.create_publisher(PointCloud2, "landmarks/filtered", qos)
        subscribe = (
            create_draining_subscription if self.params["drain"] else Node.create_subscription
        )
        subscribe(
            self, PointCloud2, "landmarks/measured", self._relay, qos, raw=self.params["raw"]
        )
        self.get_logger().info(
            f"relaying {'raw bytes' if self.params['raw'] else 'messages'}"
            f"{', draining the queue' if self.params['drain'] else ''}"
        )

    def _relay(self, msg: PointCloud2 | bytes) -> None:
        """Publish the message as received (a PointCloud2 object, or bytes when ``raw``)."""
        self.received += 1
        self.out_pub.publish(msg)


def main(args: Sequence[str] | None = None) -> None:
    """``relay_node``."""
    sys.exit(run_node(RelayNode, args))


if __name__ == "__main__":
    main()
