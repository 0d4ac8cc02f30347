"""Dr.Jit's thread count, around a bug of Mitsuba 3.9.

With one Dr.Jit thread, Mitsuba 3.9 never returns from reading or writing
an EXR file of more than one block (a scene's environment map, ``Bitmap.
write``): ``docs/engineering-notes.md``, "Dask workers".  On one core, two
threads cost ``path`` nothing but cost the splat's many short kernels 1.75x
(each waits for the other thread's turn on the core).  So a process whose
renders should run on one thread (a one-core machine, a one-core cluster
worker) keeps 2 threads outside the plugin's renders, for Mitsuba's file
I/O, and its renders run on one (:func:`rendering`).

Only the processes that are the project's own call :func:`configure`: the
command line (``python -m mi_splat``) and cluster workers.  Importing the
package changes nothing: in a user's process Dr.Jit's thread count is the
user's, and a render leaves it as it found it.
"""

from __future__ import annotations

import contextlib

_RENDER = {'threads': None}     # (the renders' thread count, where it is 1 and Dr.Jit's is 2)


def configure(threads: int | None = None):
    """Renders on ``threads`` Dr.Jit threads (default: Dr.Jit's count now);
    Dr.Jit's count is set to it, or to 2 where it is 1."""
    import drjit as dr
    n = int(threads or dr.thread_count())
    if n < 1:
        raise ValueError(f'threads: a thread count >= 1, got {n}')
    dr.set_thread_count(max(2, n))
    _RENDER['threads'] = n if n < 2 else None


@contextlib.contextmanager
def rendering():
    """While a render runs: Dr.Jit's thread count at the renders' own."""
    n = _RENDER['threads']
    if n is None:
        yield
        return
    import drjit as dr
    dr.set_thread_count(n)
    try:
        yield
    finally:
        dr.set_thread_count(2)
