"""The live view of the rig, without ROS: schemas, derived messages, dashboard state and servers.

* :mod:`.schemas` builds the ros2msg definitions (message and service) that Foxglove decodes;
* :mod:`.derive` makes the messages the standard panels need (markers, compressed images) and
  maps tail shapes to image pixels;
* :mod:`.live` holds the dashboard's bounded state (last 20 s of thrust, latest frame, ...);
* :mod:`.foxglove_bridge` wraps the Foxglove WebSocket server, behind :mod:`.subprotocol_gate`
  (which accepts both names of the protocol); :mod:`.web` serves the page.

The rclpy adapter is ``robochlam_nodes.nodes.view_bridge_node``.
"""
