"""A campaign's independent tasks run here, in local processes, or on a Dask distributed cluster.

Every campaign in drogue (films to track, Monte Carlo batches to fly, blind diagnosis
cases) is a list of independent calls of one module-level function. :func:`run_tasks`
runs them

- in this process, one after the other (``jobs=1``);
- in a pool of ``jobs`` local processes (the default: on one machine it starts in a
  fraction of the time a local Dask cluster takes, ``benchmarks/bench_campaign.py``);
- on the Dask distributed cluster whose scheduler is at ``scheduler``
  (``tcp://host:8786``). Every worker must have drogue installed and reach the
  inputs and outputs by the same paths (a shared folder, or fsspec URLs).

The results come back in the tasks' order whatever the order they finish in, so a
campaign's output does not depend on where it ran. A task that raises is reported
with its key and the error, and the others go on. On a cluster, a task whose worker
dies is run again on another worker by the scheduler (up to its
``distributed.scheduler.allowed-failures``); the task's outputs must therefore be
written atomically (run files are: :class:`drogue.runfile.RunWriter`).

Progress: a task may take a ``reporter`` argument and call ``reporter.put(item)``
with a small tuple; :func:`run_tasks` hands each item to ``on_report`` in this
process, whether the task ran here, in a pool process or on a remote worker.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import queue as queue_module
import threading
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from drogue.errors import DrogueError

CONNECT_TIMEOUT_S = 10.0
"""How long a campaign tries to reach the scheduler, s."""
WORKERS_TIMEOUT_S = 60.0
"""How long a campaign waits for the first worker to join the scheduler, s."""


@dataclass(frozen=True)
class Outcome:
    """What one task came to.

    Attributes
    ----------
    key : str
        The task's name (a film's path, a batch's first run).
    value : object
        What the task returned; None if it failed.
    error : str
        "" or the one-line reason it failed.
    worker : str
        Where it ran: ``local`` or the Dask worker's address.
    """

    key: str
    value: Any
    error: str
    worker: str


class _DirectReports:
    """Reports of a task run in this process: straight to the callback."""

    def __init__(self, on_report: Callable[[tuple], None] | None):
        self.on_report = on_report

    def put(self, item: tuple) -> None:
        if self.on_report is not None:
            self.on_report(tuple(item))


class DaskReports:
    """Reports of a task on a Dask worker: an event on the campaign's topic, which the
    client that submitted it is subscribed to."""

    def __init__(self, topic: str):
        self.topic = topic

    def put(self, item: tuple) -> None:
        from distributed import get_worker  # Dask's distributed only with a scheduler

        try:
            worker = get_worker()
        except ValueError:  # not in a worker (the task was run in the client's process)
            return
        worker.log_event(self.topic, [*item, worker.address])


def run_tasks(
    function: Callable[..., Any],
    inputs: Sequence[tuple],
    keys: Sequence[str],
    *,
    scheduler: str | None = None,
    jobs: int = 1,
    reports: bool = False,
    on_report: Callable[[tuple], None] | None = None,
    on_done: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Run ``function(*inputs[k])`` for every k, here, in local processes or on a Dask cluster.

    Parameters
    ----------
    function : callable
        A module-level function (it is pickled by reference to the workers).
    inputs : sequence of tuple
        The positional arguments of each task.
    keys : sequence of str
        Each task's name, used in errors and progress.
    scheduler : str, optional
        The Dask scheduler's address (``tcp://host:8786``); None runs on this machine.
    jobs : int
        Local processes (without ``scheduler``); 1 runs the tasks in this process.
    reports : bool
        Pass a reporter as the task's last argument (``reporter.put(tuple)``); with a
        Dask scheduler, each item arrives with the worker's address appended.
    on_report : callable, optional
        Called in this process with each reported tuple.
    on_done : callable, optional
        Called in this process with each :class:`Outcome` as it finishes.

    Returns
    -------
    list of Outcome
        In the order of ``inputs``.

    Raises
    ------
    DrogueError
        No scheduler answers at ``scheduler``, or no worker joins it.
    """
    if len(inputs) != len(keys):
        raise ValueError("one key per task")
    if scheduler:
        return _on_dask(function, inputs, keys, scheduler, reports, on_report, on_done)
    if jobs <= 1 or len(inputs) <= 1:
        return _here(function, inputs, keys, reports, on_report, on_done)
    return _in_pool(function, inputs, keys, min(jobs, len(inputs)), reports, on_report, on_done)


def _failed(key: str, exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, DrogueError) else f"{type(exc).__name__}: {exc}"
    return text if text.startswith(str(key)) else f"{key}: {text}"


def _here(function, inputs, keys, reports, on_report, on_done) -> list[Outcome]:
    outcomes = []
    for key, args in zip(keys, inputs, strict=True):
        extra = (_DirectReports(on_report),) if reports else ()
        try:
            outcome = Outcome(key, function(*args, *extra), "", "local")
        except Exception as exc:  # the campaign goes on; the error names the task
            outcome = Outcome(key, None, _failed(key, exc), "local")
        outcomes.append(outcome)
        if on_done is not None:
            on_done(outcome)
    return outcomes


def _in_pool(function, inputs, keys, jobs, reports, on_report, on_done) -> list[Outcome]:
    context = mp.get_context("spawn")  # no fork of a process that holds threads (rich's bar, OpenCV's pool)
    outcomes: dict[int, Outcome] = {}
    with mp.Manager() if reports else contextlib.nullcontext() as manager, cf.ProcessPoolExecutor(jobs, mp_context=context) as pool:
        messages = manager.Queue() if reports else None
        extra = (messages,) if reports else ()
        futures = {pool.submit(function, *args, *extra): k for k, args in enumerate(inputs)}
        pending = set(futures)
        while pending:
            finished, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            _drain(messages, on_report)
            for future in finished:
                k = futures[future]
                try:
                    outcomes[k] = Outcome(keys[k], future.result(), "", "local")
                except Exception as exc:  # a broken pool names the task too
                    outcomes[k] = Outcome(keys[k], None, _failed(keys[k], exc), "local")
                if on_done is not None:
                    on_done(outcomes[k])
        _drain(messages, on_report)
    return [outcomes[k] for k in range(len(inputs))]


def _drain(messages, on_report) -> None:
    if messages is None:
        return
    while True:
        try:
            item = messages.get_nowait()
        except queue_module.Empty:
            return
        if on_report is not None:
            on_report(tuple(item))


def connect(scheduler: str):
    """A Dask client on the scheduler at ``scheduler``, with at least one worker joined.

    Raises
    ------
    DrogueError
        Nothing answers there within :data:`CONNECT_TIMEOUT_S`, or no worker joins within
        :data:`WORKERS_TIMEOUT_S`.
    """
    try:
        from distributed import Client  # Dask's distributed only with a scheduler
    except ImportError:  # pragma: no cover - a dependency, but a broken install should say so
        raise DrogueError("--scheduler: Dask distributed is not installed (pip install 'dask[distributed]')") from None
    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise DrogueError(f"--scheduler {scheduler}: no Dask scheduler answers there ({exc})") from None
    try:
        client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
    except (TimeoutError, OSError):
        client.close()
        raise DrogueError(f"--scheduler {scheduler}: no worker joined the scheduler within {WORKERS_TIMEOUT_S:.0f} s") from None
    return client


def _on_dask(function, inputs, keys, scheduler, reports, on_report, on_done) -> list[Outcome]:
    from distributed import as_completed  # Dask's distributed only with a scheduler

    client = connect(scheduler)
    topic = f"drogue-{uuid.uuid4().hex[:12]}"
    lock = threading.Lock()
    try:
        if reports and on_report is not None:

            def handler(event) -> None:  # on the client's event loop
                with lock:
                    try:
                        on_report(tuple(event[1]))
                    except Exception:  # a progress display must not stop the campaign
                        pass

            client.subscribe_topic(topic, handler)
        extra = (DaskReports(topic),) if reports else ()
        campaign = uuid.uuid4().hex[:8]
        futures = {}
        for k, args in enumerate(inputs):
            future = client.submit(function, *args, *extra, key=f"drogue-{campaign}-{k}", pure=False)
            futures[future] = k
        outcomes: dict[int, Outcome] = {}
        for future in as_completed(list(futures), loop=client.loop):
            k = futures[future]
            worker = _worker_of(client, future)
            if future.status == "finished":
                outcomes[k] = Outcome(keys[k], future.result(), "", worker)
            else:
                exc = future.exception()
                outcomes[k] = Outcome(keys[k], None, _failed(keys[k], exc), worker)
            future.release()
            if on_done is not None:
                with lock:
                    on_done(outcomes[k])
        return [outcomes[k] for k in range(len(inputs))]
    finally:
        if reports and on_report is not None:
            client.unsubscribe_topic(topic)
        client.close()


def _worker_of(client, future) -> str:
    try:
        where = client.who_has([future]).get(future.key, ())
    except Exception:
        where = ()
    return where[0] if where else "cluster"
