"""Test devices (ROS-free): faithful fakes of the rig's hardware on pseudo-terminals.

Each plays a device's firmware byte for byte so that the real host code (the backends in
:mod:`robochlam_nodes.rig`, pyserial, ``dynamixel_sdk``) runs against it unchanged: tests, the
virtual rig, benches and demos use them; the rig's backends never import them.

* :mod:`.pty`: the shared base (the pty, the stable symlink, the thread, start/stop, ``with``).
* :mod:`.adc`: the strain-gauge ADC's microcontroller (``PtyAdcDevice``) and its output pacing.
* :mod:`.motor`: the motor controller's firmware (``FakeMotorController``).
* :mod:`.dynamixel_emulator`: an X-series servo (``FakeDynamixel``; also a process,
  ``python -m robochlam_nodes.devices.dynamixel_emulator --link PATH``).
* :mod:`.rig_sim`: not a fake but the project's own firmware in simavr, both boards coupled
  through the virtual rig's tail (``robochlam rig-sim``).
"""
