"""Thin rclpy nodes: declare parameters, convert messages, call the science."""

#: The namespace every robochlam topic lives under.
NAMESPACE = "/robochlam"
