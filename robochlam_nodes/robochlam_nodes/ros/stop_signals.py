"""What a node process does with stop signals once its stop has begun (imports only signal)."""

import signal


def ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on: for a node process whose stop has begun.

    A terminal's Ctrl-C reaches the whole process group and the supervisor (or ros2 launch) then
    signals each node process too; a second SIGINT could land while the interpreter finalizes,
    after it has put back the default action, and kill the process (exit -2: "killed by SIGINT
    at the stop").
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
