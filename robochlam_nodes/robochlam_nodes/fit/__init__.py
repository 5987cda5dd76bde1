"""Fit the tail's bending stiffness and the fluid's drag from measured data (ROS-free)."""
