"""Runs the units (videos) of a SOURCE in parallel, with a per-video cache.

- ``local`` (default): a process pool over the local CPU cores (``workers=1`` runs in
  this process, no pool).
- ``ray``: the same work as Ray tasks, on a local Ray instance or on an existing
  cluster (``address``).

Each finished video is written to ``cache_dir`` by the driver as soon as it arrives
(atomically), keyed by the video's name and checked against a fingerprint of its
file(s) and settings. A rerun loads what is cached and computes only the rest, so an
interrupted run resumes where it stopped, and results are merged by video name so
nothing is counted twice. Results are returned sorted by name: the table does not
depend on which worker finished first, nor on the engine.

Ctrl-C (or SIGTERM, which ``scopepilot stats`` turns into the same interrupt) tears the
workers down at once — running videos are abandoned, not finished — and raises
:class:`RunInterrupted`, which carries what had finished (already in the cache).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field, model_validator

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources import SourceError, Unit, read_unit

FLUSH_EVERY_S = 0.2
"""Seconds between progress messages from a worker (keeps inter-process traffic small)."""
TEARDOWN_TIMEOUT_S = 2.0
"""Seconds a terminated worker gets to exit before it is killed."""


class EngineConfig(BaseModel):
    """How to run the work.

    Attributes
    ----------
    engine : {"local", "ray"}
    workers : int or None
        Parallel workers (local processes, or Ray CPUs of a local instance); None = all cores.
    address : str or None
        Ray only: address of an existing cluster (``auto``, ``ray://host:10001``, ...).
    cache_dir : Path or None
        Where per-video results go; None disables caching.
    in_process : bool or None
        Local only: run in this process instead of a pool; None = when ``workers`` is 1
        (a pool of one worker is only useful to measure pool overhead).
    """

    model_config = ConfigDict(frozen=True)

    engine: Literal["local", "ray"] = "local"
    workers: int | None = Field(default=None, ge=1)
    address: str | None = None
    cache_dir: Path | None = None
    in_process: bool | None = None

    @model_validator(mode="after")
    def _address_needs_ray(self) -> "EngineConfig":
        if self.address is not None and self.engine != "ray":
            raise ValueError("--address is only for --engine ray")
        return self

    def n_workers(self) -> int:
        return self.workers or os.cpu_count() or 1


class ProgressSink(Protocol):
    """Receives progress (the CLI shows it as a rich progress bar)."""

    def start(self, n_videos: int, n_frames: int | None) -> None: ...
    def frames(self, n: int) -> None: ...
    def video_done(self, name: str, n_frames: int, cached: bool) -> None: ...


class _NoProgress:
    def start(self, n_videos, n_frames): pass
    def frames(self, n): pass
    def video_done(self, name, n_frames, cached): pass


@dataclass
class RunResult:
    """Outcome of :func:`run_units`.

    Attributes
    ----------
    records : list of TipRecords
        Finished videos, sorted by name.
    from_cache, computed : list of str
        Names of the videos loaded from the cache and computed in this run.
    failed : dict of str to str
        Video name → error message (their results are absent; a rerun retries them).
    bad_input : list of str
        The failed videos whose file is at fault (unreadable, malformed, NaN positions).
    pending : list of str
        Videos not finished when the run was interrupted (empty otherwise).
    """

    records: list[TipRecords] = field(default_factory=list)
    from_cache: list[str] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    bad_input: list[str] = field(default_factory=list)
    pending: list[str] = field(default_factory=list)


class RunInterrupted(KeyboardInterrupt):
    """The run was interrupted (Ctrl-C, SIGTERM); ``result`` holds what had finished, sorted."""

    def __init__(self, result: RunResult) -> None:
        super().__init__("interrupted")
        self.result = result


class _Batcher:
    """Collects a reader's per-frame progress and forwards it at most every FLUSH_EVERY_S."""

    def __init__(self, put) -> None:
        self.put, self.pending, self.last = put, 0, time.monotonic()

    def __call__(self, n: int) -> None:
        self.pending += n
        if time.monotonic() - self.last >= FLUSH_EVERY_S:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.put(self.pending)
            self.pending, self.last = 0, time.monotonic()


def _work(unit: Unit, queue) -> tuple[str, TipRecords | None, str | None, bool]:
    """Worker body shared by both engines: read one unit, report progress to ``queue``.

    Returns ``(name, records, error, bad_input)``; ``bad_input`` when the error is the
    file's own (a :class:`SourceError`: rerunning will not help, fixing the file will).
    """
    batch = _Batcher(queue.put if queue is not None else (lambda n: None))
    try:
        rec = read_unit(unit, batch)
        return unit.name, rec, None, False
    except SourceError as e:  # its message names the file and the fix
        return unit.name, None, str(e), True
    except Exception as e:  # reported per video; the other videos go on
        return unit.name, None, f"{type(e).__name__}: {e}", False
    finally:
        batch.flush()


_QUEUE = None
"""A pool worker's progress queue, inherited at start (a multiprocessing queue cannot be pickled
with each task)."""


def _one_opencv_thread() -> None:
    # One OpenCV thread per worker process: parallelism comes from the processes.
    import cv2
    cv2.setNumThreads(1)


def _init_worker(queue=None) -> None:
    _one_opencv_thread()
    global _QUEUE
    _QUEUE = queue
    # Ctrl-C reaches the whole process group: the driver alone handles it and stops the
    # workers, so that they do not each print a KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_work(unit: Unit):
    return _work(unit, _QUEUE)


def _load_cached(units: list[Unit], keys: dict[str, str], cache_dir: Path | None,
                 result: RunResult, progress: ProgressSink) -> list[Unit]:
    """Fill ``result`` from the cache; return the units still to compute."""
    todo = []
    for unit in units:
        path = cache_dir / unit.cache_name() if cache_dir else None
        if path is not None and path.is_file():
            try:
                rec, fp = TipRecords.load(path)
            except Exception:  # a damaged entry is recomputed, not trusted
                rec, fp = None, None
            if rec is not None and fp == keys[unit.name] and rec.name == unit.name:
                result.records.append(rec)
                result.from_cache.append(unit.name)
                progress.frames(rec.n_frames)
                progress.video_done(unit.name, rec.n_frames, cached=True)
                continue
        todo.append(unit)
    return todo


@dataclass
class _Run:
    """What the engines need to record a finished unit."""

    keys: dict[str, str]
    cache_dir: Path | None
    result: RunResult
    progress: ProgressSink

    def finish(self, unit: Unit, rec: TipRecords | None, err: str | None, bad_input: bool = False) -> None:
        if err is not None:
            self.result.failed[unit.name] = err
            if bad_input:
                self.result.bad_input.append(unit.name)
            return
        if self.cache_dir is not None:  # at once: an interrupted run keeps every finished video
            rec.save(self.cache_dir / unit.cache_name(), self.keys[unit.name])
        self.result.records.append(rec)
        self.result.computed.append(unit.name)
        self.progress.video_done(unit.name, rec.n_frames, cached=False)


def _run_local(todo: list[Unit], config: EngineConfig, run: _Run) -> None:
    in_process = config.in_process if config.in_process is not None else config.n_workers() == 1
    if in_process:
        for unit in todo:
            run.finish(unit, *_work(unit, _DirectQueue(run.progress))[1:])
        return
    ctx = mp.get_context("spawn")  # fork after OpenCV/rich threads started can deadlock
    # SimpleQueue.put writes to the pipe before returning (Queue.put hands over to a feeder
    # thread), so a video's last progress count is readable before its result arrives
    queue = ctx.SimpleQueue()
    before = set(mp.active_children())
    pool = ProcessPoolExecutor(max_workers=min(config.n_workers(), len(todo)), mp_context=ctx,
                               initializer=_init_worker, initargs=(queue,))
    try:
        futures = {pool.submit(_pool_work, u): u for u in todo}
        while futures:
            done, _ = wait(futures, timeout=0.1, return_when=FIRST_COMPLETED)
            _drain_simple(queue, run.progress)
            for fut in done:
                run.finish(futures.pop(fut), *fut.result()[1:])
        _drain_simple(queue, run.progress)
    except BaseException:
        _tear_down(pool, set(mp.active_children()) - before)
        raise
    pool.shutdown()


def _tear_down(pool: ProcessPoolExecutor, workers) -> None:
    """Stop the pool now: drop queued videos and terminate the running workers.

    ``shutdown`` alone would wait for every running video to finish (minutes); the
    workers are this run's own child processes, so terminating them loses only work
    that is not yet cached.
    """
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        proc.terminate()
    deadline = time.monotonic() + TEARDOWN_TIMEOUT_S
    for proc in workers:
        proc.join(max(deadline - time.monotonic(), 0.0))
        if proc.is_alive():
            proc.kill()
            proc.join()


class _DirectQueue:
    def __init__(self, progress: ProgressSink) -> None:
        self.progress = progress

    def put(self, n: int) -> None:
        self.progress.frames(n)


def _drain_simple(queue, progress: ProgressSink) -> None:
    while not queue.empty():
        progress.frames(queue.get())


def _drain(queue, progress: ProgressSink) -> None:
    while True:
        try:
            n = queue.get_nowait()
        except Exception:  # queue.Empty, or ray.util.queue.Empty
            return
        progress.frames(n)


def _run_ray(todo: list[Unit], config: EngineConfig, run: _Run) -> None:
    try:
        import ray
        from ray.util.queue import Queue
    except ImportError as e:
        raise RuntimeError(f"--engine ray: Ray is not installed ({e}); install it with "
                           "`pip install 'scopepilot[scale]'`") from None
    started_here = not ray.is_initialized()
    if started_here:
        _ray_init(ray, config)
    refs = {}
    try:
        queue = Queue()
        remote = ray.remote(num_cpus=1)(_ray_work)
        refs = {remote.remote(u, queue): u for u in todo}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.1)
            _drain(queue, run.progress)
            for ref in ready:
                run.finish(refs.pop(ref), *ray.get(ref)[1:])
        _drain(queue, run.progress)
        queue.shutdown()
    except BaseException:
        for ref in refs:  # stop the running tasks now, not when they finish
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()


def _ray_init(ray, config: EngineConfig) -> None:
    """Start a local Ray instance, or connect to ``config.address``; RuntimeError naming the flag."""
    kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        if config.address:
            ray.init(address=config.address, **kwargs)
        else:
            ray.init(num_cpus=config.n_workers(), **kwargs)
    except Exception as e:  # Ray raises many kinds (ConnectionError, RuntimeError, ...); all mean the same here
        where = f"--address {config.address}" if config.address else "--engine ray"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise RuntimeError(f"{where}: cannot start or reach Ray ({first}); check the address, "
                           "or use --engine local") from None


def _ray_work(unit: Unit, queue):
    _one_opencv_thread()
    return _work(unit, queue)


def run_units(units: list[Unit], config: EngineConfig | None = None,
              progress: ProgressSink | None = None) -> RunResult:
    """Compute (or load from the cache) the tips of every unit.

    Parameters
    ----------
    units : list of Unit
        From :func:`scopepilot.clinical.sources.discover`; names must be unique.
    config : EngineConfig, optional
        Engine, workers, cache; default: local pool over all cores, no cache.
    progress : ProgressSink, optional
        Receives frame and video counts.

    Returns
    -------
    RunResult
        Records sorted by video name; failures listed (not raised), their videos not cached.

    Raises
    ------
    RunInterrupted
        On Ctrl-C / SIGTERM, after the workers are stopped; ``.result`` has the finished
        videos (cached) and the ``pending`` ones.
    """
    config = config or EngineConfig()
    progress = progress or _NoProgress()
    names = [u.name for u in units]
    if len(set(names)) != len(names):
        raise ValueError("run_units: video names must be unique (each is counted once)")
    hints = [u.frames_hint for u in units]
    progress.start(len(units), sum(hints) if all(hints) else None)
    if config.cache_dir is not None:
        config.cache_dir.mkdir(parents=True, exist_ok=True)
    # each key once, before any video is read: a file that changes during the run is redone next time
    run = _Run({u.name: u.fingerprint() for u in units}, config.cache_dir, RunResult(), progress)
    try:
        todo = _load_cached(units, run.keys, config.cache_dir, run.result, progress)
        if todo:
            (_run_ray if config.engine == "ray" else _run_local)(todo, config, run)
    except KeyboardInterrupt:
        finished = set(run.result.from_cache) | set(run.result.computed) | set(run.result.failed)
        run.result.pending = sorted(u.name for u in units if u.name not in finished)
        run.result.records.sort(key=lambda r: r.name)
        raise RunInterrupted(run.result) from None
    run.result.records.sort(key=lambda r: r.name)
    return run.result
