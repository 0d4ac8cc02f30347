"""Jobs beyond one process: a Dask ``distributed`` cluster named by one string.

``cluster=None`` (the default) runs a job in this process, as always;
``'local'`` or ``'local:N'`` starts a ``LocalCluster`` of N worker processes
(2 by default) for the job and closes it after; ``'tcp://host:port'`` uses an
existing scheduler (a Slurm or PBS allocation through ``dask-jobqueue``, or
workstations running ``dask worker``).  Each worker runs one task at a time
(one Dask thread) and keeps Dr.Jit's own thread count (every core of its
machine): set to one thread inside a Dask worker, Dr.Jit 1.5 hung the
splat's render (``path`` rendered), so the workers of a local cluster share
the cores.  Dask is an optional extra (``pip install mi_splat[cluster]``).

A task names its scene by file (resolved on the worker: a shared file system,
the usual case on a cluster); a scene object cannot travel and is refused.
"""

from __future__ import annotations

import contextlib
import sys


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


@contextlib.contextmanager
def client(address: str | None, timeout: float = 10.0):
    """A Dask ``Client`` for ``address`` while the block runs (``None``: no
    cluster, the job runs in this process).  A scheduler that cannot be
    reached is a ``ConnectionError`` within ``timeout`` seconds."""
    if address is None:
        yield None
        return
    kind, arg = _parse(address)
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ImportError("cluster: Dask's distributed is not installed "
                          "(pip install 'mi_splat[cluster]')") from e
    if kind == 'local':
        with LocalCluster(n_workers=arg, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as c:
            yield c
        return
    try:
        c = Client(arg, timeout=f'{timeout}s')
    except (OSError, TimeoutError) as e:
        raise ConnectionError(f'cluster: cannot reach the Dask scheduler at {arg} within '
                              f'{timeout:g} s ({e})') from None
    try:
        link = getattr(c, 'dashboard_link', None)
        if link:
            print(f'cluster: dashboard at {link}', file=sys.stderr)
        yield c
    finally:
        c.close()


def setup_worker(variant: str):
    """In a task: Mitsuba's variant and the plugin."""
    import mitsuba as mi
    if mi.variant() != variant:
        mi.set_variant(variant)
    import mi_splat  # noqa: F401,F811  (registers the plugin)


def map_tasks(c, fn, tasks: list, desc: str, show_progress: bool = True):
    """``fn(*task)`` for every task, in this process (``c`` is None) or as
    one Dask task each; yields ``(index, result)`` as they finish (a task
    on a worker that dies runs again elsewhere: Dask's own retry)."""
    from .progress import progress
    if c is None:
        for i, task in enumerate(progress(tasks, desc=desc, enabled=show_progress)):
            yield i, fn(*task)
        return
    from distributed import as_completed
    futures = [c.submit(fn, *task, pure=False) for task in tasks]    # (keys unique per call)
    index = {f.key: i for i, f in enumerate(futures)}
    for f in progress(as_completed(futures), desc=desc, enabled=show_progress,
                      total=len(futures)):
        yield index[f.key], f.result()
