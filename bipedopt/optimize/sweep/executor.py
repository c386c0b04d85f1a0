"""Running a sweep's work units: here, on an executor, or on a local priority pool.

Any ``concurrent.futures.Executor`` runs the units; the local pool (:func:`_local_pool`)
starts the bisections before the chains still waiting.

A work unit is a module-level function and its arguments (a process pool pickles the
function by reference), the gait's name first. Its result is the list of points it solved.
"""

from __future__ import annotations

import functools
import heapq
import signal
import threading
from collections.abc import Iterator
from concurrent.futures import (
    FIRST_COMPLETED,
    BrokenExecutor,
    CancelledError,
    Executor,
    Future,
    ProcessPoolExecutor,
    wait,
)

from bipedopt.exceptions import BipedOptError


class SweepWorkerError(BipedOptError):
    """A sweep worker process died (e.g. killed for lack of memory).

    The points finished so far are kept in ``out``; re-running the same sweep with the
    same ``out`` resumes from them.
    """

    def __init__(self, reason: str):
        super().__init__(f"a sweep worker died ({reason}); the finished points are kept in "
                         "the sweep's out= file: re-run the same command to resume (fewer "
                         "--jobs if memory is short)")


class _PriorityPool(Executor):
    """An executor that feeds ``pool`` at most ``slots`` units at a time, by priority.

    ``priority(fn)``: smaller runs first. A bisection (priority 0) becomes ready only
    when the chains around its range end have finished, and it is on the path to the
    sweep's result: a ``ProcessPoolExecutor`` runs its queue in order, so behind every
    chain submitted at the start it would begin only with the last chain and then run
    alone. Ties go by each gait's own submission count (a unit's first argument is its
    gait), then by submission order: the gaits of
    :func:`~bipedopt.optimize.sweep.sweep_gaits`, whose threads submit their chains at
    the same time, take turns, so that no gait's range ends wait for all the chains of
    another. The futures are this executor's own (``pool`` sees a unit only when a slot
    is free), so that a pending unit can still be overtaken or cancelled.
    """

    def __init__(self, pool: Executor, slots: int, priority):
        self.pool, self.slots, self.priority = pool, max(1, int(slots)), priority
        self._heap: list = []
        self._lock, self._running, self._count = threading.Lock(), 0, 0
        self._turns: dict = {}  # units submitted per gait (the unit's first argument)
        self.interrupted = False  # (set by stop_workers: a broken pool is an interrupt)

    def submit(self, fn, /, *args, **kwargs) -> Future:
        """Queue ``fn(*args, **kwargs)`` by priority; it reaches ``pool`` when a slot frees."""
        fut: Future = Future()
        group = args[0] if args and isinstance(args[0], str) else None
        with self._lock:
            turn = self._turns[group] = self._turns.get(group, -1) + 1
            heapq.heappush(self._heap, (self.priority(fn), turn, self._count, fut, fn, args,
                                        kwargs))
            self._count += 1
        self._dispatch()
        return fut

    def _dispatch(self) -> None:
        while True:
            with self._lock:
                if self._running >= self.slots or not self._heap:
                    return
                *_, fut, fn, args, kwargs = heapq.heappop(self._heap)
                if not fut.set_running_or_notify_cancel():
                    continue  # (cancelled while it waited)
                self._running += 1
            try:
                inner = self.pool.submit(fn, *args, **kwargs)
            except BaseException as err:  # (e.g. a broken or shut-down pool)
                self._finished(fut, None, err)
                continue
            inner.add_done_callback(functools.partial(self._finished, fut))

    def _finished(self, fut: Future, inner: Future | None, err: BaseException | None = None):
        with self._lock:
            self._running -= 1
        if inner is not None:
            err = inner.exception() if not inner.cancelled() else CancelledError()
        if err is None:
            fut.set_result(inner.result())
        else:
            fut.set_exception(err)
        self._dispatch()

    def stop_workers(self) -> None:
        """Kill ``pool``'s worker processes at once (after Ctrl-C), their units unfinished.

        A unit records each point when it is finished, so nothing finished is lost, and
        nothing unfinished is recorded (:mod:`~bipedopt.optimize.sweep.store`). The
        units' futures then fail as of a broken pool, which :func:`_run_units` reports
        as the interrupt.
        """
        self.interrupted = True
        if callable(getattr(self.pool, "kill_workers", None)):  # (Python >= 3.14)
            self.pool.kill_workers()
            return
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.kill()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Shut ``pool`` down; ``cancel_futures`` also cancels the units still queued here."""
        if cancel_futures:
            with self._lock:
                pending, self._heap = self._heap, []
            for item in pending:
                item[-4].cancel()
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def _unit_priority(fn) -> int:
    """Bisections before chains and relaxation walks (see :class:`_PriorityPool`)."""
    return 0 if getattr(fn, "__name__", "") == "_run_bisection" else 1


def _worker_signals() -> None:
    """A local worker ignores Ctrl-C (its sweep stops it) and dies of SIGTERM.

    Ctrl-C in a terminal reaches every process of its group: the sweep, which stops its
    workers (:meth:`_PriorityPool.stop_workers`), and the workers, which would otherwise
    each print a traceback, the idle ones too.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _local_pool(jobs: int) -> _PriorityPool:
    """A ``ProcessPoolExecutor`` of ``jobs`` workers behind a :class:`_PriorityPool`."""
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_signals)
    return _PriorityPool(pool, jobs, _unit_priority)


def _run_units(executor: Executor | None, units, tick=None, every: float = 2.0,
               follow=None) -> Iterator[list]:
    """Run work units here or on ``executor``; yield each unit's points as it finishes.

    ``tick()`` is called every ``every`` seconds while units run on the executor (the
    progress line counts the points already appended to the store). ``follow(i)``, called
    after the caller has taken the points of unit ``i`` (units numbered in submission
    order), returns further units to run (none by default).

    Raises:
        SweepWorkerError: a worker process of ``executor`` died.
        KeyboardInterrupt: Ctrl-C (the local pool's workers are stopped), or the local
            pool was stopped for it.
    """
    units = list(units)
    if executor is None:
        yield from _run_here(units, follow)
    else:
        yield from _run_on(executor, units, tick, every, follow)


def _run_here(units: list, follow) -> Iterator[list]:
    """:func:`_run_units` in this process, in order (followers after the units so far)."""
    i = 0
    while i < len(units):
        fn, args = units[i]
        yield fn(*args)
        units += follow(i) if follow is not None else []
        i += 1


def _run_on(executor: Executor, units: list, tick, every: float,
            follow) -> Iterator[list]:
    """:func:`_run_units` on ``executor``: all submitted at once, followers as they come."""
    futures: dict[Future, int] = {executor.submit(fn, *args): i
                                  for i, (fn, args) in enumerate(units)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=every, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                for fn, args in follow(futures[fut]) if follow is not None else []:
                    new = executor.submit(fn, *args)
                    futures[new] = len(futures)
                    pending.add(new)
            if not done and tick is not None:
                tick()
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        if isinstance(executor, _PriorityPool):
            executor.stop_workers()
        raise
    except BrokenExecutor as err:
        for fut in futures:
            fut.cancel()
        if getattr(executor, "interrupted", False):
            raise KeyboardInterrupt from err
        raise SweepWorkerError(str(err)) from err
