"""The nodes as processes in an isolated ROS domain: latency, lossless rate, RSS, profiles."""
