"""Supervision of the node processes of ``robochlam run``: restart, backoff, a restart budget.

A :class:`Supervisor` owns one child process per unit: a node module, or a process group of
modules composed in one process (``robochlam run`` composes the analysis nodes; every node of a
group exits, restarts and is reported with its process). When a child exits while the run
goes on, it is restarted after an exponential backoff (``backoff_initial_s`` doubling up to
``backoff_max_s``; a child that ran for ``stable_s`` starts again from the initial delay), at
most ``budget`` times per ``window_s`` seconds; past the budget, or with ``respawn=False``, it
stays down and the rest keeps running. A child that exits with :data:`CONFIG_EXIT` reported a
configuration error (one line, by ``ros.node_process``): restarting it cannot help, so it is
never restarted. Every exit and restart is an :class:`Event`; :class:`SupervisorDiagnostics`
publishes them (and the state of every node) on /diagnostics.

The supervisor itself is plain Python (processes and a clock): the tests drive it with short
``python -c`` children and an explicit clock.
"""

from __future__ import annotations

import signal
import subprocess
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from robochlam_nodes.checks import require_above_zero

#: Exit code of a node process whose configuration is invalid (never restarted).
CONFIG_EXIT = 2
#: Exit code of a node process whose lifecycle node was finalized (restarted like a crash);
#: the value of ``ros.lifecycle.FINALIZED_EXIT``, kept here so this module needs no rclpy.
FINALIZED_EXIT = 3


@dataclass(frozen=True, slots=True)
class RestartPolicy:
    """How exited nodes are restarted.

    Attributes:
        respawn: Restart exited nodes at all (``robochlam run --no-respawn``: False).
        backoff_initial_s: Delay before the first restart [s].
        backoff_max_s: Largest delay between two restarts [s].
        budget: Restarts allowed per node within ``window_s``.
        window_s: Length of the budget window [s].
        stable_s: A child that ran this long resets its backoff to the initial delay [s].
    """

    respawn: bool = True
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 8.0
    budget: int = 5
    window_s: float = 60.0
    stable_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("backoff_initial_s", "backoff_max_s", "window_s", "stable_s"):
            require_above_zero(name, getattr(self, name), "s")
        if self.backoff_max_s < self.backoff_initial_s:
            raise ValueError(
                f"backoff_max_s ({self.backoff_max_s} s) must be >= backoff_initial_s "
                f"({self.backoff_initial_s} s)"
            )
        if isinstance(self.budget, bool) or int(self.budget) != self.budget or self.budget < 0:
            raise ValueError(f"budget must be an integer >= 0, got {self.budget}")


#: Exit status of a node process whose rmw teardown hung past its bound and was ended by its own
#: SIGALRM (``compose.rmw_teardown_bounded``, ``node_process.EXIT_BOUND_S``).
TEARDOWN_BOUND_EXIT = -signal.SIGALRM


def describe_exit(code: int) -> str:
    """A process exit code in words: ``exited 1``, ``killed by SIGKILL``."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    if code == CONFIG_EXIT:
        return f"exited {code} (configuration error)"
    if code == FINALIZED_EXIT:
        return f"exited {code} (lifecycle shutdown: finalized)"
    return f"exited {code}"


@dataclass(frozen=True, slots=True)
class Event:
    """One exit, restart or give-up of a node.

    Attributes:
        t_s: Supervisor clock [s] (seconds since the supervisor started).
        node: Node name (the module's last component without ``_node``).
        kind: ``exited``, ``restarted`` or ``given_up``.
        message: One line for the user.
        code: Exit code of the exit that caused it (None for a restart).
    """

    t_s: float
    node: str
    kind: str
    message: str
    code: int | None = None


#: What one child process runs: a node module, or several composed in one process.
Unit = str | tuple[str, ...]


def unit_modules(unit: Unit) -> tuple[str, ...]:
    """The node modules of a unit, in start order."""
    return (unit,) if isinstance(unit, str) else tuple(unit)


@dataclass
class _Child:
    unit: Unit
    names: tuple[str, ...]
    process: subprocess.Popen | None = None
    started_s: float = 0.0
    delay_s: float = 0.0
    restart_at_s: float | None = None
    restarts: deque[float] = field(default_factory=deque)
    restart_count: int = 0
    failures: list[str] = field(default_factory=list)
    given_up: bool = False
    config_error: bool = False


def node_name(module: str) -> str:
    """The short name of a node module: ``robochlam_nodes.nodes.model_node`` -> ``model``."""
    leaf = module.rsplit(".", 1)[-1]
    return leaf[: -len("_node")] if leaf.endswith("_node") else leaf


class Supervisor:
    """Starts, watches and restarts one process per node module.

    Args:
        modules: Units (a node module, or a tuple of modules run in one process), in start
            order.
        spawn: Starts the process of one unit (``compose.start_node_process``).
        policy: The restart policy.
        clock: Monotonic clock [s].
        once: Modules never restarted (none in ``robochlam run``: a restarted recorder records
            into a new part, see ``bags/parts.py``).
    """

    def __init__(
        self,
        modules: Sequence[Unit],
        spawn: Callable[[Unit], subprocess.Popen],
        policy: RestartPolicy | None = None,
        clock: Callable[[], float] | None = None,
        once: frozenset[str] = frozenset(),
    ) -> None:
        import time

        self.policy = policy or RestartPolicy()
        self._spawn = spawn
        self._clock = clock or time.monotonic
        self._t0 = self._clock()
        self._children = [
            _Child(u, tuple(node_name(m) for m in unit_modules(u))) for u in modules
        ]
        self._once = once
        self.events: list[Event] = []
        #: What the stop noticed that is no failure (a teardown ended by its own bound).
        self.stop_notes: list[str] = []

    def now(self) -> float:
        """Seconds since the supervisor was created."""
        return self._clock() - self._t0

    @property
    def names(self) -> list[str]:
        """Node names, in start order."""
        return [name for c in self._children for name in c.names]

    def start(self) -> None:
        """Start every child (once)."""
        for child in self._children:
            self._start(child)

    def _start(self, child: _Child) -> None:
        child.process = self._spawn(child.unit)
        child.started_s = self.now()
        child.restart_at_s = None

    def poll(self) -> list[Event]:
        """Notice exits, schedule and perform due restarts; returns the new events."""
        new: list[Event] = []
        now = self.now()
        p = self.policy
        for child in self._children:

            def events(kind: str, text: str, code: int | None = None, c: _Child = child) -> None:
                # One event per node of the process, each naming its node.
                new.extend(Event(now, name, kind, f"{name} {text}", code) for name in c.names)

            proc = child.process
            if proc is not None:
                code = proc.poll()
                if code is None:
                    continue
                child.process = None
                ran_s = now - child.started_s
                what = describe_exit(code)
                child.failures.append(f"{what} at {now:.1f} s")
                if code == CONFIG_EXIT:
                    child.config_error = True
                    events("given_up", f"{what}; not restarted (fix the configuration)", code)
                    continue
                while child.restarts and now - child.restarts[0] > p.window_s:
                    child.restarts.popleft()
                if not p.respawn or any(m in self._once for m in unit_modules(child.unit)):
                    child.given_up = True
                    why = "--no-respawn" if not p.respawn else "it runs once per run"
                    events("exited", f"{what}; not restarted ({why})", code)
                    continue
                if len(child.restarts) >= p.budget:
                    child.given_up = True
                    events("given_up", f"{what}; restart budget of {p.budget} per "
                           f"{p.window_s:g} s used up, left stopped", code)
                    continue
                if ran_s >= p.stable_s or child.delay_s == 0.0:
                    child.delay_s = p.backoff_initial_s
                else:
                    child.delay_s = min(2.0 * child.delay_s, p.backoff_max_s)
                child.restart_at_s = now + child.delay_s
                events("exited", f"{what}; restart {len(child.restarts) + 1} of {p.budget} in "
                       f"{child.delay_s:.1f} s", code)
            elif child.restart_at_s is not None and now >= child.restart_at_s:
                child.restarts.append(now)
                child.restart_count += 1
                self._start(child)
                events("restarted", f"restarted ({child.restart_count} so far)")
        self.events.extend(new)
        return new

    @property
    def config_errors(self) -> list[str]:
        """Nodes that stopped on a configuration error."""
        return [name for c in self._children if c.config_error for name in c.names]

    def alive(self) -> list[str]:
        """Nodes whose process is running now."""
        return [name for c in self._children if c.process is not None for name in c.names]

    def states(self) -> list[tuple[str, str, int]]:
        """(node, state, restarts) of every node; state: running, restarting, stopped."""
        out: list[tuple[str, str, int]] = []
        for c in self._children:
            if c.process is not None:
                state = "running"
            elif c.restart_at_s is not None:
                state = "restarting"
            else:
                state = "stopped"
            out.extend((name, state, c.restart_count) for name in c.names)
        return out

    def failures(self) -> dict[str, list[str]]:
        """Node -> its failures (every exit while the run went on), for the nodes that failed."""
        return {name: list(c.failures) for c in self._children if c.failures for name in c.names}

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT every running child, wait (bounded), kill what is left; node -> exit code.

        An exit code other than 0 at the stop also counts as a failure of that node.
        """
        running = [c for c in self._children if c.process is not None]
        for child in running:
            assert child.process is not None
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGINT)
        codes: dict[str, int] = {}
        for child in running:
            assert child.process is not None
            try:
                code = child.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                child.process.kill()
                code = child.process.wait(timeout=timeout_s)
                child.failures.append(f"did not stop within {timeout_s:g} s of SIGINT, killed")
            else:
                if code == TEARDOWN_BOUND_EXIT:
                    # The node's clean-up had run; rmw's part of its destruction hung and the
                    # process ended itself (compose.rmw_teardown_bounded): stopped, said so.
                    self.stop_notes.append(
                        f"{', '.join(child.names)}: rmw's teardown did not end within its bound "
                        "after the clean-up; the process ended itself (SIGALRM, stacks above)")
                    code = 0
                elif code:
                    child.failures.append(f"{describe_exit(code)} at the stop")
            codes.update(dict.fromkeys(child.names, code))
            child.process = None
        return codes

    def summary(self) -> str:
        """One line naming every failed node and how, or "" when none failed."""
        parts = []
        for name, failures in self.failures().items():
            parts.append(f"{name} failed: {', '.join(failures)}")
        return "; ".join(parts)


class SupervisorDiagnostics:
    """Publishes the supervisor's node states and events on /diagnostics from the run process.

    One status per node, named ``robochlam/supervisor: <node>``: OK running, WARN restarted
    within the budget window or restarting, ERROR stopped after a failure.
    """

    def __init__(self, supervisor: Supervisor, dds: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from robochlam_nodes.ros import diagnostics as diag
        from robochlam_nodes.ros.dds import apply_dds_mode
        from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE as NAMESPACE

        apply_dds_mode(dds)
        self._supervisor = supervisor
        self._diag = diag
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = Node("supervisor", namespace=NAMESPACE, context=self._context)
        self.diagnostics = diag.Diagnostics(self._node, hardware_id="robochlam run")
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._last: dict[str, Event] = {}
        self.update([])

    def update(self, events: Sequence[Event]) -> None:
        """Take new events into the statuses; publish at once when there are any."""
        diag = self._diag
        for event in events:
            self._last[event.node] = event
        window = self._supervisor.policy.window_s
        now = self._supervisor.now()
        for name, state, restarts in self._supervisor.states():
            last = self._last.get(name)
            if state == "running":
                recent = last is not None and now - last.t_s < window
                level = diag.WARN if recent else diag.OK
                message = last.message if recent and last is not None else "running"
            elif state == "restarting":
                level = diag.WARN
                message = last.message if last is not None else "restarting"
            else:
                level = diag.ERROR
                message = last.message if last is not None else "stopped"
            self.diagnostics.set(name, level, message, state=state, restarts=restarts)
        if events:
            self.diagnostics.publish()

    def set_recording(self, message: str, gap_s: float) -> None:
        """Status ``robochlam/supervisor: recording``: WARN for the rest of the run after a gap.

        A recording with a gap stays one for good, so the status does not revert to OK.
        """
        self.diagnostics.set("recording", self._diag.WARN, message, gap_s=f"{gap_s:.2f}")
        self.diagnostics.publish()

    def spin_once(self, timeout_s: float) -> None:
        """Let the node's timer publish (waits up to ``timeout_s``)."""
        self._executor.spin_once(timeout_sec=timeout_s)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        import rclpy

        self._executor.remove_node(self._node)
        self._node.destroy_node()
        self._executor.shutdown()
        rclpy.try_shutdown(context=self._context)
