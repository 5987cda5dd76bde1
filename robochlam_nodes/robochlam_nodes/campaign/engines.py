"""Where the campaign's tasks run: in this process, a process pool, or a Dask cluster.

Every engine runs :func:`robochlam_nodes.campaign.tasks.run_task` on each task and yields
``(task, result)`` as results arrive (completion order); the caller orders them. The process
pool uses the ``forkserver`` start method (no fork of a process that may hold threads). The Dask
engine (``--scheduler ADDRESS``, the optional ``distributed`` package:
requirements/cluster.txt) submits the same function to the scheduler; the workers read the bags
at the paths given (a path they share with this machine), and only the JSON-ready results come
back.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from robochlam_nodes.campaign.errors import CampaignError, CampaignInterrupted
from robochlam_nodes.campaign.tasks import BagTask, FitTask, run_task

Task = BagTask | FitTask
Outcome = tuple[Task, dict[str, Any]]
StopRequest = Callable[[], bool]
#: How often a waiting engine looks at the stop request [s].
POLL_S = 0.2


def run_serial(tasks: Sequence[Task], stop: StopRequest | None = None) -> Iterator[Outcome]:
    """Run the tasks one after the other in this process."""
    for task in tasks:
        if stop is not None and stop():
            raise CampaignInterrupted("campaign stopped")
        yield task, run_task(task)


def run_pool(tasks: Sequence[Task], jobs: int, stop: StopRequest | None = None
             ) -> Iterator[Outcome]:
    """Run the tasks on a pool of ``jobs`` worker processes (``jobs`` = 1: in this process).

    On a stop request the tasks not yet started are cancelled and the running ones awaited
    (their results are yielded, so that they are cached), then CampaignInterrupted is raised.
    """
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    if jobs == 1 or len(tasks) <= 1:
        yield from run_serial(tasks, stop)
        return
    context = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context,
                             initializer=_ignore_sigint) as pool:
        pending: dict[Future[dict[str, Any]], Task] = {pool.submit(run_task, t): t
                                                       for t in tasks}
        stopping = False
        while pending:
            done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                if not future.cancelled():
                    yield task, future.result()
            if not stopping and stop is not None and stop():
                stopping = True
                for future in list(pending):
                    if future.cancel():
                        pending.pop(future)
        if stopping:
            raise CampaignInterrupted("campaign stopped")


def _ignore_sigint() -> None:
    """Make a pool worker ignore SIGINT.

    Ctrl-C reaches the whole process group; the parent's stop request, not a KeyboardInterrupt
    killing the worker mid-task, ends the campaign.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: How long the Dask client waits for a scheduler that does not answer [s].
DASK_CONNECT_TIMEOUT_S = 20.0


def run_dask(tasks: Sequence[Task], address: Any, stop: StopRequest | None = None,
             connect_timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> Iterator[Outcome]:
    """Run the tasks on a Dask distributed cluster (a scheduler address, or a Client).

    ``connect_timeout_s`` bounds the wait for a scheduler address that does not answer [s].

    Raises:
        CampaignError: Without the ``distributed`` package, or when the scheduler cannot be
            reached.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise CampaignError("--scheduler needs the optional 'distributed' package: pip install "
                            "-r requirements/cluster.txt") from None
    own = not isinstance(address, Client)
    try:
        client = Client(address, timeout=f"{connect_timeout_s}s") if own else address
    except OSError as exc:
        raise CampaignError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        # pure=False: the same task object run twice (a retry) is two runs, not a cache hit.
        futures = client.map(run_task, list(tasks), pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        completed = as_completed(futures)
        for future in completed:
            yield by_key[future.key], future.result()
            if stop is not None and stop():
                for other in futures:
                    if not other.done():
                        other.cancel()
                raise CampaignInterrupted("campaign stopped")
    finally:
        if own:
            client.close()
