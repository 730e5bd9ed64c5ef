"""The run layer: worker pools, ordered pipelines, progress and the Ray engine, shared by the batch commands.

Three ways to spread work, all handing results back **in input order** (so the files a run writes do not depend
on how it ran):

- :func:`map_with_progress`: a function over a list of tasks, in a process pool when ``workers > 1``.
- :func:`staged_map`: work in two halves, the first (decoding and the model pass of a batch) in a few threads
  ahead, the second (the calibration, which holds the GIL) in the calling thread; ``pitchcal calibrate`` and
  ``Calibrator.calibrate_many`` run so.
- :func:`ordered_map`: a function over an iterable in a few threads with a bounded lookahead; the video pipelines
  and ``--workers`` runs take one model batch per call, so decoding the next batch, the model and the calibration
  of the previous batch overlap (:func:`pipeline_threads`). :class:`SolvePool` runs the per-image calibration
  (:class:`pitchcal.pipeline.solver.FrameSolver`, pure numpy/OpenCV/scipy) in worker processes.
- :func:`ray_map`: a function over a list of tasks on Ray workers (``--engine ray``), one actor per worker.

A run that owns its process keeps the libraries' own thread pools out of the way (:func:`one_thread_per_call`) and
its heap bounded without giving memory back after every frame (:func:`bound_heap`).

Every process pool uses one start method, :data:`START_METHOD`: ``forkserver`` where the platform has it (a forked
child of a process whose OpenCV or torch threads have run can deadlock), else ``spawn``; the one exception is
``pitchcal evaluate``'s pool, which forks on purpose (its workers run numpy only and skip the re-import).
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing as mp
import os
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

START_METHOD = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
ENGINES = ("local", "ray")


def usable_cpus() -> int:
    """The cores this process may run on (its CPU affinity where the OS has one; a container may allow fewer than
    the machine has)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


HEAP_MMAP_THRESHOLD = 4 << 20
"""Allocations of this size or more (a decoded HD or 4K frame, a model batch) get their own memory map."""
HEAP_TRIM_THRESHOLD = 64 << 20
"""Free space at the top of a heap up to this size is kept for the next frame's arrays, not returned."""
_heap_bounded = False


def bound_heap() -> bool:
    """Keep a long run's resident memory from growing with its length (glibc only; elsewhere a no-op).

    glibc raises its mmap threshold each time a large block mapped on its own is freed, so that after the first
    frames every decoded frame and model batch is carved from the heaps of the threads that allocate them, whose
    freed space fragments and is not returned: on a 3840x2160 video the resident memory grew by about 10 MB a frame
    (3.8 GB peak at 120 frames, 6.2 GB at 360, ``bench/memory_bounds.py``). A fixed threshold (``mallopt``) keeps
    large blocks mapped on their own, returned to the system when freed.

    A fixed threshold also leaves glibc's trim threshold at its 128 kB default, so the heaps gave back the space of
    each frame's smaller arrays (evidence maps, crops, the solver's work) and the kernel zeroed it again for the
    next frame: 1.3-1.4 million minor page faults and 5.4-5.9 s of system time on a 414-frame real clip (``pitchcal
    video``, 24-25 s). Up to :data:`HEAP_TRIM_THRESHOLD` of free space at a heap's top is kept instead: 0.39-0.44
    million faults and 2.2-2.5 s, with a peak resident memory 3-7% higher (839-866 MB against 808-813;
    ``bench/results/real_video.md``). Returns whether it was set."""
    global _heap_bounded
    if _heap_bounded:
        return True
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None)  # the process's own symbols, libc's among them: no library search at start-up
        m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
        _heap_bounded = bool(libc.mallopt(m_mmap_threshold, HEAP_MMAP_THRESHOLD))
        if _heap_bounded:
            libc.mallopt(m_trim_threshold, HEAP_TRIM_THRESHOLD)
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    return _heap_bounded


@contextlib.contextmanager
def one_thread_per_call() -> Iterator[None]:
    """While a run keeps the CPUs busy with frames in flight (batches pipelined, model passes beside the
    calibration), OpenCV's parallel loops and the BLAS run each call in the calling thread: their own thread pools
    only contend with the run's threads for the same CPUs, and idle OpenBLAS threads spin. The settings before are
    restored at the end; ONNX Runtime's threads are set apart (:func:`pipelined_model_threads`). Where SciPy is
    not imported yet, the BLAS are limited from a thread of its own once it has imported SciPy (threadpoolctl's limit
    reaches only the libraries loaded when it is made): the Calibrator imports SciPy in the background
    (:func:`pitchcal._lazy.prefetch`), and waiting here for that import held a 96-frame run's first model pass back
    by 0.25 s.

    Measured on this project's 2-CPU machine, in interleaved whole runs (``bench/results/cpu.md``): ``pitchcal
    calibrate`` on 96 frames spent 1-16% fewer CPU seconds in each of 10 pairs and was faster in 8; ``pitchcal
    video`` on a real 414-frame clip, with the heap's trim threshold (:func:`bound_heap`), 15-23% fewer in two of
    three pairs and as many in the third. The files are the same. The settings are the process's: the runs that
    own it use this (``pitchcal calibrate``'s folder run, :func:`pitchcal.video.process_video`), not the
    :class:`pitchcal.Calibrator` methods, between whose batches other code runs."""
    import cv2
    from threadpoolctl import threadpool_limits

    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    limits: list[Any] = []

    def limit_blas() -> None:
        try:  # SciPy's own BLAS loaded first: a limit made before it loads does not reach it
            import scipy.linalg  # noqa: F401
        except ImportError:
            pass
        limits.append(threadpool_limits(1, user_api="blas"))

    later = None
    if _imported("scipy.linalg"):
        limit_blas()
    else:
        later = threading.Thread(target=limit_blas, name="pitchcal-blas-limit", daemon=True)
        later.start()
    try:
        yield
    finally:
        if later is not None:
            later.join()
        for limit in limits:
            limit.restore_original_limits()
        cv2.setNumThreads(before)


def _imported(name: str) -> bool:
    """Whether the module ``name`` is imported whole (another thread may be importing it: then its entry in
    ``sys.modules`` is there already, marked as initialising)."""
    module = sys.modules.get(name)
    return module is not None and not getattr(getattr(module, "__spec__", None), "_initializing", False)


def mp_context() -> Any:
    """The multiprocessing context of every pitchcal process pool (:data:`START_METHOD`)."""
    return mp.get_context(START_METHOD)


def map_with_progress(fn: Callable[[T], R], tasks: Sequence[T], workers: int, label: str) -> list[R]:
    """Run ``fn`` over ``tasks`` in order (a process pool when ``workers > 1``), with :func:`rate_progress`'s bar
    (on a terminal)."""
    out: list[R] = []
    with rate_progress(label, "tasks", total=len(tasks), transient=True, quiet=not sys.stderr.isatty()) as bar:
        if workers > 1:
            with mp_context().Pool(workers) as pool:
                for r in pool.imap(fn, tasks, chunksize=4):
                    out.append(r)
                    bar.advance()
        else:
            for r in map(fn, tasks):
                out.append(r)
                bar.advance()
    return out


def track_progress(items: Sequence[T], label: str, unit: str = "frames", quiet: bool = False) -> Iterator[T]:
    """``items`` one by one, under :func:`rate_progress`'s bar (transient), each counted once the loop body is done
    with it (``continue`` included)."""
    with rate_progress(label, unit, quiet=quiet, total=len(items), transient=True) as bar:
        for item in items:
            yield item
            bar.advance()


class ProgressBar:
    """The handle :func:`rate_progress` yields: ``bar(done, total)`` sets the count (a resumed run's first call
    reports the items already done; ``total`` None keeps the total), ``bar.advance(n)`` adds to it; keyword
    arguments update the bar's fields."""

    def __init__(self, progress: Any, task: Any, start: float) -> None:
        self._progress, self._task, self._start = progress, task, start
        self._origin: tuple[float, float] | None = None
        self._done = 0.0

    def __call__(self, done: float, total: float | None = None, **fields: Any) -> None:
        now = time.perf_counter()
        if self._origin is None:  # the rate counts from here: the items done before this run are not in it
            self._origin = (now, float(done))
        t0, d0 = self._origin
        rate = (done - d0) / (now - t0) if now > t0 else 0.0
        self._done = float(done)
        self._progress.update(self._task, completed=done, total=total, rate=rate, **fields)

    def advance(self, n: float = 1, **fields: Any) -> None:
        if self._origin is None:
            self._origin = (self._start, self._done)
        self(self._done + n, None, **fields)  # None: the total stays


@contextlib.contextmanager
def rate_progress(
    label: str,
    unit: str = "frames",
    quiet: bool = False,
    total: float | None = None,
    transient: bool = False,
    fields: dict[str, str] | None = None,
) -> Iterator[ProgressBar]:
    """The one progress bar of every pitchcal command, on stderr (stdout stays the command's data): label, bar,
    done/total, rate, elapsed and remaining time.

    Args:
        unit: what the rate counts (``frames/s``). quiet: no bar at all. total: None until the first update says.
        transient: the bar disappears when done. fields: name -> format spec of values shown beside the count
            (``{"loss": ".5f"}``), given to the updates as keyword arguments (NaN until then).
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    extra = [TextColumn(f"{name} {{task.fields[{name}]:{spec}}}") for name, spec in (fields or {}).items()]
    columns = (TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), *extra,
               TextColumn(f"{{task.fields[rate]:.2f}} {unit}/s"), TimeElapsedColumn(), TimeRemainingColumn())  # fmt: skip
    with Progress(*columns, console=Console(stderr=True), disable=quiet, transient=transient) as progress:
        initial: dict[str, Any] = {name: math.nan for name in fields or {}}
        task = progress.add_task(label, total=total, rate=0.0, **initial)
        yield ProgressBar(progress, task, time.perf_counter())


def pipeline_threads(workers: int, batch: int, passes: int = 1) -> int:
    """Batches in flight for ``workers`` calibration workers, ``batch`` images per batch and up to ``passes``
    model passes at once (:attr:`pitchcal.pipeline.Detector.concurrent_passes`).

    One worker (the default): one batch in calibration in this process and one for each model pass, so that the
    decoding and model passes (OpenCV and ONNX Runtime or torch release the GIL) overlap the calibration; more:
    one being decoded, those in the model, and enough in calibration to keep the worker processes busy."""
    passes = max(1, passes)
    return 1 + passes if workers <= 1 else 1 + passes + -(-workers // max(1, batch))


def pipelined_model_threads() -> int | None:
    """The model's intra-op threads for a pipelined run of many batches in one process: half the CPUs, so that
    two passes run at once (:func:`staged_map`'s two model threads, or :func:`pipeline_threads`' batches in
    flight), or None to keep the default (``PITCHCAL_THREADS`` is set, or there is one CPU).

    On this project's 2-CPU machine a 1-thread pass costs ~20% less CPU than a 2-thread one (ONNX Runtime's
    threads wait on each other), and two of them beside the calibration keep the CPUs busier: ``pitchcal
    calibrate`` on 96 frames ran in 13.08 s against 13.78 s (medians of 12 runs each in ABBA order, 10 of the 12
    pairs faster; ``bench/results/cpu.md``). A single batch (one image) keeps all the threads: its pass is the
    wait."""
    cpus = usable_cpus()
    return None if os.environ.get("PITCHCAL_THREADS") or cpus < 2 else cpus // 2


def batched(items: Iterable[T], n: int) -> Iterator[list[T]]:
    """``items`` in lists of ``n`` (the last one shorter), pulled lazily: ``itertools.batched`` of Python 3.12."""
    if n < 1:
        raise ValueError(f"batch size must be >= 1, got {n}")
    chunk: list[T] = []
    for item in items:
        chunk.append(item)
        if len(chunk) == n:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def read_ahead(items: Iterable[T], depth: int) -> Iterator[T]:
    """``items``, made in a daemon thread up to ``depth`` ahead of the consumer: for a producer that releases the
    GIL (a video decoder: FFmpeg decodes and converts the frames outside it) while the consuming thread is the
    slow one. An exception of ``items`` is raised where its next item would have been; a consumer that stops early
    (``close``, an exception of its own) stops the producer and closes it (its ``finally`` runs, in that thread).
    """
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    box: queue.Queue[tuple[int, Any]] = queue.Queue(depth)
    stop = threading.Event()
    item_, error_, end_ = 0, 1, 2

    def put(entry: tuple[int, Any]) -> bool:
        while not stop.is_set():
            try:
                box.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        it = iter(items)
        try:
            for x in it:
                if not put((item_, x)):
                    break
            else:
                put((end_, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            put((error_, e))
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name="pitchcal-read-ahead", daemon=True)
    thread.start()
    try:
        while True:
            kind, x = box.get()
            if kind == end_:
                break
            if kind == error_:
                raise x
            yield x
    finally:
        stop.set()
        thread.join()


def ordered_map(fn: Callable[[T], R], items: Iterable[T], threads: int) -> Iterator[R]:
    """``map(fn, items)`` with up to ``threads`` calls in flight in a thread pool, yielding results in order.

    ``items`` is pulled lazily (at most ``threads`` ahead of the consumer), so a generator that decodes frames
    keeps only a few batches in memory. With ``threads <= 1`` it is the plain ``map`` in the calling thread. An
    exception of ``fn`` is raised where its result would have been yielded."""
    if threads <= 1:
        yield from map(fn, items)
        return
    window: deque[Future[R]] = deque()
    with ThreadPoolExecutor(threads, thread_name_prefix="pitchcal-stage") as ex:
        try:
            for item in items:
                window.append(ex.submit(fn, item))
                if len(window) >= threads:
                    yield window.popleft().result()
            while window:
                yield window.popleft().result()
        finally:
            for f in window:
                f.cancel()


class _InFlight:
    """One item's second half in :func:`staged_map`: its steps, and the work they wait for (None once they have
    returned their result)."""

    def __init__(self, steps: Any) -> None:
        self.steps = steps
        self.waiting: Future[Any] | None = None
        self.value: Any = None

    @property
    def done(self) -> bool:
        return self.waiting is None


def staged_map(
    first: Callable[[T], Any], second: Callable[[Any], Any], items: Iterable[T], threads: int, ahead: int
) -> StagedRun:
    """The results of ``second(first(item))`` for each item, in order: ``first`` in ``threads`` threads of a
    pool, up to ``ahead`` items beyond those in their second half, and ``second`` in the calling thread.

    For work in two halves of which only the second holds the GIL: the model half (decoding, ONNX Runtime, both
    outside the GIL) of the next batches goes on in the pool while this thread calibrates the last one (Python and
    numpy, under the GIL). Calibrating in one thread, not in each of the pipeline's threads, leaves nothing to
    fight over the GIL: where three threads each ran model and calibration in turn, all three were at times in
    their calibrations, with a CPU idle (``bench/results/cpu.md``).

    ``second`` returns :data:`pitchcal.pipeline.steps.Steps`: the work each item's steps yield (the flip test's
    mirrored pass) runs in a thread of its own while this thread goes on with the next item's second half, and
    the item's steps resume after that. The first halves of the first ``ahead + 1`` items start at once, when the
    run is made: what the caller does before it asks for the first result (a progress bar's imports, the solver's)
    overlaps the first model passes. Later items are pulled lazily; an exception of ``first`` or of the steps is
    raised where its item's result would have been yielded (a step's exception is thrown into its steps first)."""
    return StagedRun(first, second, items, threads, ahead)


class StagedRun(Iterator[Any]):
    """The iterator of :func:`staged_map`: its pool, its aside thread and the items in flight. Closed (threads
    joined, the items not started cancelled) when it is exhausted, by :meth:`close` or as a context manager."""

    def __init__(
        self, first: Callable[[Any], Any], second: Callable[[Any], Any], items: Iterable[Any], threads: int, ahead: int
    ) -> None:
        self._first, self._second, self._items = first, second, iter(items)
        self._pool = ThreadPoolExecutor(max(1, threads), thread_name_prefix="pitchcal-stage")
        self._aside = ThreadPoolExecutor(1, thread_name_prefix="pitchcal-aside")
        self._window: deque[Future[Any]] = deque()
        self._active: deque[_InFlight] = deque()
        self._closed = False
        try:
            for _ in range(max(1, ahead) + 1):
                if not self._submit_next():
                    break
        except BaseException:
            self._shutdown()
            raise
        self._results = self._run()

    def __next__(self) -> Any:
        return next(self._results)

    def __enter__(self) -> StagedRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop: the items not started are cancelled, the steps in flight closed, the threads joined; the iterator
        is exhausted from then on."""
        self._results.close()  # its end shuts down, unless it never started
        self._shutdown()

    def _shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        for f in self._window:
            f.cancel()
        for entry in self._active:
            entry.steps.close()
        self._pool.shutdown(wait=True)
        self._aside.shutdown(wait=True)

    def _submit_next(self) -> bool:
        """The next item's first half into the pool; False when there are no more items."""
        for item in self._items:
            self._window.append(self._pool.submit(self._first, item))
            return True
        return False

    def _run(self) -> Generator[Any, None, None]:
        from pitchcal.pipeline.steps import send_outcome

        def advance(entry: _InFlight, outcome: Callable[[], Any]) -> None:
            """Send the entry's steps ``outcome()`` and start the work they yield next, or keep their result."""
            try:
                entry.waiting = self._aside.submit(send_outcome(entry.steps, outcome))
            except StopIteration as stop:
                entry.waiting, entry.value = None, stop.value

        def finished(keep: int) -> Iterator[Any]:
            """The results of the oldest items, in order, until ``keep`` items are left waiting."""
            active = self._active
            while active and (active[0].done or len(active) > keep):
                head = active[0]
                if head.done:
                    yield active.popleft().value
                else:
                    assert head.waiting is not None
                    advance(head, head.waiting.result)

        try:
            while self._window:
                entry = _InFlight(self._second(self._window.popleft().result()))
                advance(entry, lambda: None)  # a new generator's first step takes None
                self._active.append(entry)
                yield from finished(keep=1)
                self._submit_next()
            yield from finished(keep=0)
        finally:
            self._shutdown()


# ---------------------------------------------------------------------------------------- calibration pool
_SOLVER: Any = None


def _init_solver(solver: Any) -> None:
    global _SOLVER
    _SOLVER = solver


def _solve_in_worker(args: tuple[Any, ...]) -> Any:
    return _SOLVER.solve(*args)


class SolvePool:
    """Worker processes that run one :class:`~pitchcal.pipeline.solver.FrameSolver` (a Calibrator's
    ``frame_solver``: plain settings, no model).

    ``solve([(id, image, keypoints, lines), ...])`` returns the :class:`~pitchcal.pipeline.ImageResult` of each,
    in order, exactly what the solver returns in this process (the same code on the same inputs). A worker that
    dies (out of memory) breaks the pool: that call raises, and the next call starts a new pool."""

    def __init__(self, solver: Any, processes: int) -> None:
        self.processes = max(1, int(processes))
        self._initargs = (getattr(solver, "frame_solver", solver),)
        self._ex: ProcessPoolExecutor | None = None
        ex = self._executor()
        for _ in range(self.processes):  # start the workers now: their start overlaps the first model pass
            ex.submit(int)

    def _executor(self) -> ProcessPoolExecutor:
        if self._ex is None:
            ctx = mp_context()
            if START_METHOD == "forkserver":  # the server imports the solver's module once, not each worker
                ctx.set_forkserver_preload([type(self._initargs[0]).__module__])
            self._ex = ProcessPoolExecutor(
                self.processes, mp_context=ctx, initializer=_init_solver, initargs=self._initargs
            )
        return self._ex

    def solve(self, calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        ex = self._executor()
        futures = [ex.submit(_solve_in_worker, c) for c in calls]
        try:
            return [f.result() for f in futures]
        except BrokenProcessPool:
            self.close()
            raise

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def __enter__(self) -> SolvePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------- Ray
class EngineError(RuntimeError):
    """The engine asked for cannot run (Ray not installed, no cluster at the address)."""


def require_ray() -> Any:
    """The ``ray`` module, or :class:`EngineError` with the one line that says how to get it."""
    try:
        import ray
    except ImportError:
        raise EngineError(
            "--engine ray needs Ray, which is not installed: pip install 'pitchcal[ray]'"
        ) from None
    return ray


def ray_init(address: str | None, num_cpus: int | None = None) -> Any:
    """Connect to the Ray cluster at ``address`` (None: start a local one on this machine, ``num_cpus`` of it)."""
    ray = require_ray()
    if ray.is_initialized():
        return ray
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=num_cpus, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise EngineError(f"cannot start or reach Ray at {address or 'a local cluster'}: {e}") from None
    return ray


class _Worker:
    """A Ray actor: builds its state once (``setup()``), then runs ``fn(state, task)`` per task."""

    def __init__(self, setup: Callable[[], Any], threads: int) -> None:
        if threads > 0:
            try:
                import torch

                torch.set_num_threads(threads)
            except ImportError:
                pass
        self.state = setup()

    def run(self, fn: Callable[[Any, Any], Any], task: Any) -> Any:
        return fn(self.state, task)


def ray_map(
    fn: Callable[[Any, T], R],
    tasks: Sequence[T],
    setup: Callable[[], Any],
    workers: int | None = None,
    address: str | None = None,
    cpus_per_worker: int = 1,
) -> Generator[R, None, None]:
    """``fn(state, task)`` for every task on Ray actors, yielding the results in task order.

    Each of ``workers`` actors (default: as many as the cluster's CPUs allow, at most one per task) calls
    ``setup()`` once (load the models) and then runs tasks; ``fn``, ``setup`` and the tasks must pickle (module
    level functions, paths, settings). ``address`` None starts a local Ray on this machine. The actors are
    killed at the end, also when the consumer stops early."""
    if not tasks:  # nothing to do (a resumed run): no Ray to start
        return
    ray = ray_init(address, num_cpus=None if address else (workers * cpus_per_worker if workers else None))
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_worker)
    workers = max(1, min(workers, len(tasks)))
    remote = ray.remote(num_cpus=cpus_per_worker)(_Worker)
    actors = [remote.remote(setup, cpus_per_worker) for _ in range(workers)]
    try:
        from ray.util import ActorPool

        pool = ActorPool(actors)
        yield from pool.map(lambda a, t: a.run.remote(fn, t), list(tasks))
    finally:
        for a in actors:
            ray.kill(a)
