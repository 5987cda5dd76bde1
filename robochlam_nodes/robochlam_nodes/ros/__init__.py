"""ROS 2 adapters shared by the nodes: DDS confinement, parameters, diagnostics, conversions."""
