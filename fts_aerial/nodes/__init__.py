"""Thin rclpy nodes: parameters and messages in, core calls, messages out."""
