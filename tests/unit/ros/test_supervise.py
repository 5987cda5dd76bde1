"""The supervisor of `robochlam run`: restarts with backoff, a budget, config errors left down."""

import signal
import subprocess
import sys
import time

import pytest

from robochlam_nodes.ros.supervise import (
    CONFIG_EXIT,
    RestartPolicy,
    Supervisor,
    describe_exit,
    node_name,
)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _spawner(code_of: dict[str, list[int]], started: list[str]):
    """Children exiting at once with the next code of their module (-1: keep running)."""

    def spawn(module: str) -> subprocess.Popen:
        started.append(module)
        codes = code_of[module]
        code = codes.pop(0) if len(codes) > 1 else codes[0]
        forever = ("import signal, sys, time; "
                   "signal.signal(signal.SIGINT, lambda *_: sys.exit(0)); time.sleep(60)")
        script = forever if code == -1 else f"raise SystemExit({code})"
        return subprocess.Popen([sys.executable, "-c", script])

    return spawn


def _poll_until(sup: Supervisor, clock: FakeClock, kinds: set[str], timeout_s: float = 20.0):
    """Poll (real time for the children, the fake clock unchanged) until an event kind shows."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        events = sup.poll()
        if any(e.kind in kinds for e in events):
            return events
        time.sleep(0.01)
    raise TimeoutError(f"no {kinds} event within {timeout_s} s")


def test_an_exited_node_is_restarted_after_a_doubling_backoff_within_its_budget():
    clock = FakeClock()
    started: list[str] = []
    policy = RestartPolicy(backoff_initial_s=0.5, backoff_max_s=1.5, budget=3, window_s=60)
    sup = Supervisor(["pkg.model_node", "pkg.other_node"],
                     _spawner({"pkg.model_node": [1], "pkg.other_node": [-1]}, started),
                     policy, clock=clock)
    sup.start()
    delays = []
    try:
        for _ in range(3):
            exited = _poll_until(sup, clock, {"exited"})
            (event,) = exited
            assert event.node == "model" and event.code == 1
            delays.append(float(event.message.split(" in ")[1].split(" s")[0]))
            assert sup.poll() == []  # not yet due
            clock.t += delays[-1]
            assert [e.kind for e in sup.poll()] == ["restarted"]
        given_up = _poll_until(sup, clock, {"given_up"})
        assert "budget of 3" in given_up[0].message
        assert delays == [0.5, 1.0, 1.5]
        assert started.count("pkg.model_node") == 4
        assert sup.alive() == ["other"]  # the rest keeps running
        assert "model failed: exited 1 at" in sup.summary()
    finally:
        sup.stop()
    assert "other" not in sup.failures()


def test_a_configuration_error_is_never_restarted():
    clock = FakeClock()
    started: list[str] = []
    sup = Supervisor(["pkg.gauge_node"], _spawner({"pkg.gauge_node": [CONFIG_EXIT]}, started),
                     clock=clock)
    sup.start()
    events = _poll_until(sup, clock, {"given_up"})
    clock.t += 100.0
    assert sup.poll() == []
    assert started == ["pkg.gauge_node"]
    assert sup.config_errors == ["gauge"]
    assert "configuration error" in events[0].message


def test_no_respawn_leaves_the_node_stopped_and_names_it():
    clock = FakeClock()
    started: list[str] = []
    sup = Supervisor(["pkg.model_node"], _spawner({"pkg.model_node": [3]}, started),
                     RestartPolicy(respawn=False), clock=clock)
    sup.start()
    (event,) = _poll_until(sup, clock, {"exited"})
    assert "--no-respawn" in event.message
    clock.t += 100.0
    assert sup.poll() == []
    assert sup.states() == [("model", "stopped", 0)]


def test_a_killed_child_is_described_by_its_signal():
    assert describe_exit(-9) == "killed by SIGKILL"
    assert describe_exit(1) == "exited 1"
    assert "configuration" in describe_exit(CONFIG_EXIT)
    assert node_name("robochlam_nodes.nodes.strain_gauge_node") == "strain_gauge"


def test_a_child_that_ran_long_enough_restarts_after_the_initial_delay_again():
    clock = FakeClock()
    started: list[str] = []
    policy = RestartPolicy(backoff_initial_s=0.5, backoff_max_s=8.0, stable_s=10.0)
    sup = Supervisor(["pkg.m_node"], _spawner({"pkg.m_node": [1]}, started), policy, clock=clock)
    sup.start()
    for expected in (0.5, 1.0):
        (event,) = _poll_until(sup, clock, {"exited"})
        assert f"in {expected:.1f} s" in event.message
        clock.t += expected
        sup.poll()
    clock.t += 20.0  # ran (by the clock) longer than stable_s before it exits
    (event,) = _poll_until(sup, clock, {"exited"})
    assert "in 0.5 s" in event.message
    sup.stop()


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [({"backoff_initial_s": 0.0}, "backoff_initial_s"), ({"budget": -1}, "budget"),
     ({"backoff_initial_s": 2.0, "backoff_max_s": 1.0}, "backoff_max_s"),
     ({"window_s": float("nan")}, "window_s")],
)
def test_a_bad_policy_is_refused_with_its_reason(kwargs, text):
    with pytest.raises(ValueError, match=text):
        RestartPolicy(**kwargs)


@pytest.mark.slow
def test_a_process_group_exits_restarts_and_fails_as_each_of_its_nodes():
    clock = FakeClock()
    started: list = []
    group = ("pkg.model_node", "pkg.monitor_node")

    def spawn(unit):
        started.append(unit)
        script = "raise SystemExit(1)" if len(started) == 1 else "import time; time.sleep(60)"
        return subprocess.Popen([sys.executable, "-c", script])

    sup = Supervisor([group], spawn,
                     RestartPolicy(backoff_initial_s=0.5), clock=clock)
    sup.start()
    try:
        exited = _poll_until(sup, clock, {"exited"})
        assert [(e.node, e.kind, e.code) for e in exited] == [("model", "exited", 1),
                                                               ("monitor", "exited", 1)]
        assert exited[1].message.startswith("monitor exited 1; restart 1 of")
        assert sup.names == ["model", "monitor"]
        assert [s for _, s, _ in sup.states()] == ["restarting", "restarting"]
        clock.t += 0.5
        restarted = sup.poll()
        assert [(e.node, e.kind) for e in restarted] == [("model", "restarted"),
                                                          ("monitor", "restarted")]
        assert started == [group, group]  # one process for both, started again as one
        assert sup.alive() == ["model", "monitor"]
        summary = sup.summary()
        assert "model failed: exited 1 at" in summary and "monitor failed: exited 1 at" in summary
    finally:
        codes = sup.stop()
    assert set(codes) == {"model", "monitor"}


def test_a_process_whose_rmw_teardown_ended_itself_at_the_stop_is_stopped_not_failed():
    # The child plays a node process whose rclpy teardown hung: on SIGINT it ends by SIGALRM
    # (compose.rmw_teardown_bounded); a child that dies by another signal is a failure.
    children = []

    def spawn(module: str) -> subprocess.Popen:
        sig = "SIGALRM" if module == "pkg.rig_node" else "SIGUSR1"
        script = ("import os, signal, sys, time; "
                  f"signal.signal(signal.SIGINT, lambda *_: os.kill(os.getpid(), signal.{sig})); "
                  "print('ready', flush=True); time.sleep(60)")
        children.append(subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE))
        return children[-1]

    sup = Supervisor(["pkg.rig_node", "pkg.other_node"], spawn, RestartPolicy())
    sup.start()
    for child in children:  # their handlers are installed
        assert child.stdout is not None and child.stdout.readline() == b"ready\n"
    codes = sup.stop(timeout_s=20.0)
    assert codes == {"rig": 0, "other": -signal.SIGUSR1}
    assert len(sup.stop_notes) == 1 and sup.stop_notes[0].startswith("rig: rmw's teardown")
    assert sup.failures() == {"other": ["killed by SIGUSR1 at the stop"]}
