"""Thin rclpy nodes: parameters in, messages in/out, call the core."""
