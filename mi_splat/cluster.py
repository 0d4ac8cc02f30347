"""Jobs beyond one process: a Dask ``distributed`` cluster named by one string.

``cluster=None`` (the default) runs a job in this process, as always;
``'local'`` or ``'local:N'`` starts a ``LocalCluster`` of N worker processes
(2 by default) for the job and closes it after; ``'tcp://host:port'`` uses an
existing scheduler (a Slurm or PBS allocation through ``dask-jobqueue``, or
workstations running ``dask worker``).  Dask is an optional extra
(``pip install mi_splat[cluster]``).

Each worker is one process that runs one task at a time (one Dask thread),
its renders on as many Dr.Jit threads as the worker has cores
(:func:`worker_threads`): ``MI_SPLAT_THREADS`` where the worker's environment
sets it, else the cores the process may run on (a Slurm or PBS job's CPU
set).  A one-core worker keeps 2 threads outside the plugin's renders, for
Mitsuba 3.9's EXR I/O (:mod:`mi_splat.threads`).  The N workers of
``'local:N'`` are pinned to ``cores // N`` cores each (at least 1).  What
the alternatives cost is measured in ``docs/cluster.md``.

A task names its scene by file or by an importable function
(:mod:`mi_splat.named`); a scene object cannot travel and is refused.
"""

from __future__ import annotations

import contextlib
import os
import sys

THREADS = 'MI_SPLAT_THREADS'
CONNECT_TIMEOUT = 10.0      # seconds to reach a scheduler before a job gives up


def _parse(address: str):
    """``('local', n)`` or ``('remote', address)``."""
    if address == 'local' or address.startswith('local:'):
        n = address.partition(':')[2] or '2'
        if not n.isdigit() or int(n) < 1:
            raise ValueError(f"cluster: 'local:N' needs a worker count N >= 1, got {address!r}")
        return 'local', int(n)
    if '://' in address:
        return 'remote', address
    raise ValueError(f"cluster: {address!r} is not 'local', 'local:N' or a scheduler address "
                     "such as 'tcp://host:8786'")


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:      # (not Linux)
        return os.cpu_count() or 1


def worker_threads() -> int:
    """The renders' Dr.Jit thread count on this worker: ``MI_SPLAT_THREADS``
    where set, else :func:`cores`."""
    n = os.environ.get(THREADS, '')
    if n and (not n.isdigit() or int(n) < 1):
        raise ValueError(f'{THREADS} must be a thread count >= 1, got {n!r}')
    return int(n) if n else cores()


def pin(cpus):
    """Run every thread of this process (and the threads they start) on
    ``cpus`` only."""
    cpus = set(cpus)
    for tid in os.listdir('/proc/self/task'):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(int(tid), cpus)


def _worker_plugin(per_worker: int | None):
    """A plugin that sets each worker up as it starts (also a worker the
    nanny starts again after one died): pinned to its ``per_worker`` cores
    (the workers of a local cluster, by their index), then Dr.Jit's thread
    count."""
    from distributed import WorkerPlugin

    class Cores(WorkerPlugin):
        # (a client that only sets threads must not replace, under the same
        # name, the plugin that pins a local cluster's restarted workers)
        name = 'mi_splat-cores' if per_worker is None else 'mi_splat-cores-pinned'

        def setup(self, worker):
            from . import threads
            if per_worker is not None and isinstance(worker.name, int) \
                    and hasattr(os, 'sched_setaffinity'):      # (Linux)
                everything = sorted(os.sched_getaffinity(0))
                first = (worker.name * per_worker) % len(everything)
                pin(everything[first:first + per_worker])
            threads.configure(worker_threads())
    return Cores()


def _dashboard() -> str | None:
    """Dask's dashboard for a local cluster where bokeh is installed."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return None
    return '127.0.0.1:0'


def _warn_many_threads(c):
    """Workers that run several tasks at once share their cores between
    renders that are timed and sized for all of them: say so."""
    many = {a: w.get('nthreads', 1) for a, w in c.scheduler_info().get('workers', {}).items()
            if w.get('nthreads', 1) > 1}
    if many:
        print(f'cluster: {len(many)} worker(s) run several tasks at once (e.g. '
              f'{next(iter(many))}: {next(iter(many.values()))} threads); start workers with '
              "'dask worker --nthreads 1' (one task at a time, Dr.Jit on all its cores)",
              file=sys.stderr)


@contextlib.contextmanager
def client(address: str | None, timeout: float | None = None):
    """A Dask ``Client`` for ``address`` while the block runs (``None``: no
    cluster, the job runs in this process).  A scheduler that cannot be
    reached is a ``ConnectionError`` within ``timeout`` seconds (default
    :data:`CONNECT_TIMEOUT`)."""
    timeout = CONNECT_TIMEOUT if timeout is None else timeout
    if address is None:
        yield None
        return
    kind, arg = _parse(address)
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ImportError("cluster: Dask's distributed is not installed "
                          "(pip install 'mi_splat[cluster]')") from e
    with contextlib.ExitStack() as stack:
        per_worker = None
        if kind == 'local':
            per_worker = max(1, cores() // arg)
            threads = os.environ.get(THREADS) or str(per_worker)
            cluster = stack.enter_context(LocalCluster(
                n_workers=arg, threads_per_worker=1, processes=True,
                dashboard_address=_dashboard(), env={THREADS: threads}))
            c = stack.enter_context(Client(cluster))
        else:
            try:
                c = Client(arg, timeout=f'{timeout}s')
            except (OSError, TimeoutError) as e:
                raise ConnectionError(f'cluster: cannot reach the Dask scheduler at {arg} '
                                      f'within {timeout:g} s ({e})') from None
            stack.callback(c.close)
            _warn_many_threads(c)
        c.register_plugin(_worker_plugin(per_worker))
        link = getattr(c, 'dashboard_link', None)
        if link:
            print(f'cluster: dashboard at {link}', file=sys.stderr)
        yield c


def setup_worker(variant: str):
    """In a task: Mitsuba's variant and the plugin."""
    import mitsuba as mi
    if mi.variant() != variant:
        mi.set_variant(variant)
    import mi_splat  # noqa: F401,F811  (registers the plugin)


def threads() -> tuple:
    """The renders' Dr.Jit thread count and the cores of this process
    (``client.run(threads)``)."""
    import drjit as dr

    from .threads import _RENDER
    return _RENDER['threads'] or dr.thread_count(), tuple(sorted(os.sched_getaffinity(0)))


_SCENE = {}         # (the scene a worker loaded last: one load per worker, not per task)


def worker_scene(name: str, res: int | None, loaded=None):
    """The scene ``name`` at ``res``, loaded once per process (a task's
    scene; :func:`map_tasks` lets go of it when it ran the tasks here).
    ``loaded``: that scene, already loaded in this process (it serves the
    tasks that run here)."""
    from .reference import load_scene
    if loaded is not None or _SCENE.get('key') != (name, res):
        _SCENE.clear()
        _SCENE.update(key=(name, res), scene=loaded or load_scene(name, res))
    return _SCENE['scene']


def where() -> str:
    """The worker running this task (``'local'`` in this process)."""
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return 'local'


def map_tasks(c, fn, tasks: list, desc: str, show_progress: bool = True):
    """``fn(*task)`` for every task, in this process (``c`` is None) or as
    one Dask task each; yields ``(index, result)`` as they finish (a task
    on a worker that dies runs again elsewhere: Dask's own retry)."""
    from .progress import progress
    if c is None:
        try:
            for i, task in enumerate(progress(tasks, desc=desc, enabled=show_progress)):
                yield i, fn(*task)
        finally:
            _SCENE.clear()      # (a scene left alive here changes later kernels)
        return
    from distributed import as_completed
    futures = [c.submit(fn, *task, pure=False) for task in tasks]    # (keys unique per call)
    index = {f.key: i for i, f in enumerate(futures)}
    # (as_completed waits on the default client's event loop unless told: with
    # another client in this process, a task run again after a worker died
    # was then awaited on two loops, a RuntimeError)
    for f in progress(as_completed(futures, loop=c.loop), desc=desc, enabled=show_progress,
                      total=len(futures)):
        yield index[f.key], f.result()
