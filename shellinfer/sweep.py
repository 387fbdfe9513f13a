"""Run a table sweep: every missing run of a grid, on all local cores or on a Dask cluster.

The executor only computes; the calling process stores each run the moment it finishes (atomic
write, see :mod:`shellinfer.tables.store`), so workers need no shared file system and a killed
sweep loses at most the runs in flight. Restarting the same command skips verified runs, recomputes
missing, interrupted or corrupt ones.

Scheduling is left to ``concurrent.futures.ProcessPoolExecutor`` (local) or
``dask.distributed.Client`` (``--dask tcp://host:8786``); nothing here schedules by hand.

This module imports only the standard library at import time: its worker initialiser must run
before numpy is imported in a spawned worker, so that BLAS thread limits take effect.
"""

from __future__ import annotations

import logging
import os
import platform
import time
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")


def _limit_threads(threads: int) -> None:
    """Worker initialiser: cap BLAS/OpenMP threads so that N workers do not oversubscribe N cores,
    and let SIGTERM end a worker's run like Ctrl-C (the deflation saves its checkpoint first)."""
    for var in _THREAD_VARS:
        os.environ[var] = str(int(threads))
    from .errors import sigterm_as_interrupt  # after the limits: the package import may load numpy

    sigterm_as_interrupt()


def _timed_call(run_fn, spec):
    """Run ``run_fn(spec)`` and return (output, wall seconds, host name)."""
    start = time.perf_counter()
    output = run_fn(spec)
    return output, time.perf_counter() - start, platform.node()


@dataclass(frozen=True)
class SweepReport:
    """What a sweep did: run ids already done, computed now, failed (id, error), discarded as corrupt."""

    already_done: tuple = ()
    computed: tuple = ()
    failed: tuple = ()
    discarded: tuple = ()
    pending: tuple = ()  # left for a later invocation (``max_runs``)
    executor: str = ""
    wall_seconds: float = 0.0
    run_wall_seconds: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.failed and not self.pending


def plan(specs, store):
    """Split ``specs`` into (done, corrupt with reason, missing) against ``store``."""
    done, corrupt, missing = [], [], []
    for spec in specs:
        status, reason = store._verify(spec)
        if status == "done":
            done.append(spec)
        elif status == "corrupt":
            corrupt.append((spec, reason))
        else:
            missing.append(spec)
    return done, corrupt, missing


def run_sweep(specs, store, *, run_fn=None, workers=None, dask=None, threads_per_run=1, max_runs=None):
    """Compute every run of ``specs`` not yet verified in ``store``; store each as it finishes.

    Parameters
    ----------
    specs : sequence of RunSpec
    store : RunStore
    run_fn : callable(RunSpec) -> RunOutput, picklable (module level). Default: the forward solver
        (:func:`shellinfer.tables.runner.solver_run`), which checkpoints a running deflation under
        ``<store>/inflight/<run_id>/`` (local executors; on Dask, in the worker's temporary
        directory) and resumes from there after a kill. Tests inject a cheap function here.
    workers : local worker processes (default: all cores); 1 runs in this process.
    dask : a scheduler address (``tcp://host:8786``) or a ``distributed.Client``; overrides ``workers``.
    threads_per_run : BLAS/OpenMP threads per local worker process.
    max_runs : compute at most this many runs now (the rest stays pending).
    """
    from .errors import InputError

    if run_fn is None:
        from functools import partial

        from .tables.runner import solver_run

        # Local runs checkpoint beside the store (it survives a reboot, travels with the store);
        # Dask workers share no file system with us, so theirs stay worker-local.
        run_fn = solver_run if dask is not None else partial(solver_run, checkpoint_root=store.inflight_dir)
    start = time.perf_counter()
    store.runs_dir.mkdir(parents=True, exist_ok=True)
    n_tmp = store.clean_temporaries()
    if n_tmp:
        log.info("removed %d temporary file(s) of an interrupted sweep", n_tmp)
    done, corrupt, missing = plan(list(dict.fromkeys(specs)), store)
    for spec, reason in corrupt:
        store.discard(spec, reason)
    for spec in done:
        store.clear_inflight(spec)  # a kill between storing a run and removing its checkpoint
    todo = [spec for spec, _ in corrupt] + missing
    todo.sort(key=lambda s: (s.vertices, s.fvk, s.poisson, s.seed))  # cheap runs first
    pending = ()
    if max_runs is not None:
        if max_runs < 0:
            raise InputError("max_runs must be >= 0")
        todo, pending = todo[:max_runs], tuple(s.run_id for s in todo[max_runs:])
    log.info("sweep: %d run(s) done, %d to compute, %d corrupt discarded, %d left pending",
             len(done), len(todo), len(corrupt), len(pending))

    computed, failed, walls = [], [], {}

    def _store(spec, result):
        output, wall, host = result
        store.write(spec, output, wall_seconds=wall, host=host)
        store.clear_inflight(spec)
        computed.append(spec.run_id)
        walls[spec.run_id] = wall
        log.info("run %s finished in %.1f s (%d/%d)", spec.run_id, wall, len(computed) + len(failed), len(todo))

    def _fail(spec, exc):
        failed.append((spec.run_id, f"{exc.__class__.__name__}: {exc}"))
        log.error("run %s failed: %s: %s", spec.run_id, exc.__class__.__name__, exc)

    executor = "none"
    if todo and dask is not None:
        executor = _run_dask(todo, run_fn, dask, _store, _fail)
    elif todo:
        n_workers = min(int(workers or os.cpu_count() or 1), len(todo))
        if n_workers < 1:
            raise InputError("workers must be >= 1")
        if n_workers == 1:
            executor = "serial"
            for spec in todo:
                try:
                    result = _timed_call(run_fn, spec)
                except Exception as exc:  # noqa: BLE001 - one failed run must not stop the sweep
                    _fail(spec, exc)
                    continue
                _store(spec, result)
        else:
            executor = f"processes:{n_workers}"
            _run_local(todo, run_fn, n_workers, threads_per_run, _store, _fail)
    return SweepReport(
        already_done=tuple(s.run_id for s in done), computed=tuple(computed), failed=tuple(failed),
        discarded=tuple(s.run_id for s, _ in corrupt), pending=pending, executor=executor,
        wall_seconds=time.perf_counter() - start, run_wall_seconds=walls,
    )


def _run_local(todo, run_fn, n_workers, threads_per_run, on_result, on_error):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # spawn, not fork: the parent may hold threads (logging, BLAS) and the thread cap must precede
    # numpy's import in the worker.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=_limit_threads,
                               initargs=(threads_per_run,))
    try:
        futures = {pool.submit(_timed_call, run_fn, spec): spec for spec in todo}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                result = future.result()
            except BrokenProcessPool as exc:
                # A worker died (killed, out of memory): every queued run fails with it. Report it once
                # per run, stop; the next invocation recomputes them.
                for other in futures:
                    if not (other.done() and other.exception() is None):
                        on_error(futures[other], exc)
                break
            except Exception as exc:  # noqa: BLE001
                on_error(spec, exc)
                continue
            on_result(spec, result)
    except KeyboardInterrupt:
        # Ctrl-C or SIGTERM of the sweep: stop the workers' runs too (each saves its checkpoint on
        # SIGTERM, see _limit_threads) instead of waiting hours for them or leaving them orphaned.
        for child in multiprocessing.active_children():
            child.terminate()
        raise
    finally:
        # Queued runs are dropped; the finished ones are already stored.
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(todo, run_fn, dask, on_result, on_error):
    from .errors import InputError

    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # optional dependency
        raise InputError("--dask needs dask[distributed]: pip install 'shellinfer[dask]'") from exc
    own = not isinstance(dask, Client)
    if own:
        try:
            client = Client(dask, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {dask}: {exc}") from exc
    else:
        client = dask
    try:
        futures = {}
        for spec in todo:
            future = client.submit(_timed_call, run_fn, spec, pure=False, key=f"shellinfer-run-{spec.run_id}")
            futures[future] = spec
        for future in as_completed(list(futures)):
            spec = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001
                on_error(spec, exc)
                continue
            on_result(spec, result)
            future.release()
        return f"dask:{client.scheduler.address}"
    finally:
        if own:
            client.close()
