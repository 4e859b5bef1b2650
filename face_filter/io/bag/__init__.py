"""rosbag2 folders with MCAP storage: raw CDR bytes in and out, by job.

- :mod:`~face_filter.io.bag.schema`: a type's full ``ros2msg`` definition and hash, BagError;
- :mod:`~face_filter.io.bag.metadata`: ``metadata.yaml`` (version 9) and offered-QoS YAML;
- :mod:`~face_filter.io.bag.writer`: :class:`Rosbag2Writer`, as rosbag2 Jazzy's MCAP plugin
  writes (mcap's ``Writer``);
- :mod:`~face_filter.io.bag.reader`: :func:`iter_bag_messages` in log-time order and
  :func:`describe_bag`, a cut or damaged file read up to its readable prefix (mcap's
  ``SeekingReader`` and ``StreamReader``);
- :mod:`~face_filter.io.bag.resync`: an MCAP file's records read past damage (skipping the
  damaged chunks, resuming at the next whole chunk), for recovery;
- :mod:`~face_filter.io.bag.recover`: ``face-filter bag recover``, a killed writer's bag
  rewritten whole.

This package's names are the ones the rest of face_filter imports.
"""

from face_filter.io.bag.metadata import (
    METADATA_VERSION,
    ROS_DISTRO,
    STORAGE_IDENTIFIER,
    offered_qos_yaml,
)
from face_filter.io.bag.reader import (
    BagDescription,
    BagMessage,
    BagWarning,
    TopicInfo,
    bag_topic_info,
    bag_topics,
    describe_bag,
    iter_bag_messages,
)
from face_filter.io.bag.schema import (
    BagError,
    MessageSchema,
    ros2msg_definition,
    type_description_hash,
)
from face_filter.io.bag.writer import Rosbag2Writer

__all__ = [
    "METADATA_VERSION",
    "ROS_DISTRO",
    "STORAGE_IDENTIFIER",
    "BagDescription",
    "BagError",
    "BagMessage",
    "BagWarning",
    "MessageSchema",
    "Rosbag2Writer",
    "TopicInfo",
    "bag_topic_info",
    "bag_topics",
    "describe_bag",
    "iter_bag_messages",
    "offered_qos_yaml",
    "ros2msg_definition",
    "type_description_hash",
]
