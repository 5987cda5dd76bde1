"""`robochlam run`'s command line wins over the default params file, for every node.

One graph start: a ``--ros-args -p`` value per node and a ``--ros-args --params-file`` with a
wildcard entry, read back from each running node through its parameter service.
"""

from __future__ import annotations

import signal
import sys
import time

import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]

#: node -> (parameter, value on the command line); actuator and monitor have their own entry
#: in config/robochlam.yaml (0.435 rad, 1.0 s), which used to win over a wildcard -p.
COMMAND_LINE = {
    "actuator": ("amplitude_rad", 0.3),
    "virtual_rig": ("stiffness_factor", 1.05),
    "strain_gauge": ("tare_duration_s", 3.0),
    "tail_tracker": ("budget_fraction", 0.7),
    "model": ("prediction_rate_hz", 12.5),
    "comparator": ("settle_periods", 1.5),
    "estimator": ("window_s", 90.0),
    "monitor": ("period_s", 0.5),
}
#: From a --params-file given after --ros-args, under /**: beats the default file's actuator entry.
FROM_FILE = ("angular_frequency_rad_s", 1.5)
#: A wildcard -p of a parameter four nodes declare (the tail's A), in exponent form.
SHARED = ("stiffness_n_m2", 7e-4, ("actuator", "virtual_rig", "model", "estimator"))


def _get(ros, client, names: list[str], timeout_s: float) -> dict[str, object] | None:
    future = client.call_async(GetParameters.Request(names=names))
    deadline = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < deadline:
        ros.executor.spin_once(timeout_sec=0.05)
    if not future.done() or future.result() is None:
        client.remove_pending_request(future)
        return None
    values = future.result().values
    return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}


@pytest.mark.graph
def test_command_line_parameters_are_the_ones_in_force_on_every_node(ros, procs, tmp_path):
    params = tmp_path / "user.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    {FROM_FILE[0]}: {FROM_FILE[1]}\n")
    ros_args = ["--params-file", str(params)]
    for name, value in COMMAND_LINE.values():
        ros_args += ["-p", f"{name}:={value}"]
    ros_args += ["-p", f"{SHARED[0]}:=7e-4"]
    run = procs.start("run", [*ROBOCHLAM, "run", "--ros-args", *ros_args])
    probe = ros.node("parameter_probe")
    expected: dict[str, dict[str, object]] = {
        node: {name: value} for node, (name, value) in COMMAND_LINE.items()
    }
    expected["actuator"][FROM_FILE[0]] = FROM_FILE[1]
    for node in SHARED[2]:
        expected[node][SHARED[0]] = SHARED[1]
    found: dict[str, dict[str, object]] = {}
    clients = {node: probe.create_client(GetParameters, f"/robochlam/{node}/get_parameters")
               for node in expected}
    deadline = time.monotonic() + 90.0
    while len(found) < len(expected) and time.monotonic() < deadline:
        assert run.running(), run.output()
        for node, client in clients.items():
            if node in found or not client.service_is_ready():
                continue
            values = _get(ros, client, list(expected[node]), timeout_s=5.0)
            if values is not None:
                found[node] = values
        ros.executor.spin_once(timeout_sec=0.1)
    assert found == expected, run.output()
    assert run.stop(signal.SIGINT) == 0, run.output()

