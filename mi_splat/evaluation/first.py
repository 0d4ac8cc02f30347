"""The first render in a new process: what a user waits for before any
kernel is in memory.

:func:`first_render` starts a Python process that loads a scene and
renders it once with ``radiance_cache_splat`` (with the given parameters)
or with Mitsuba's ``path`` (``max_depth=3``), and returns the render's
seconds (``mi.render`` and the image's evaluation; the scene's loading is
reported apart).  ``empty_cache=True`` runs it with Dr.Jit's kernel cache
on disk empty (a fresh ``HOME``: a fresh machine, CI); otherwise the
process finds the kernels that earlier processes compiled on disk.  Every
benchmark reports these beside its warm times.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

from .. import named

_SCRIPT = r'''
import json, sys, time
import drjit as dr
import mitsuba as mi
mi.set_variant(sys.argv[1])
import mi_splat
from mi_splat.reference import load_scene
t = time.perf_counter()
scene = load_scene(sys.argv[2], int(sys.argv[3]))
load = time.perf_counter() - t
params = json.loads(sys.argv[5])
integ = mi.load_dict(params) if params else mi.load_dict({'type': 'path', 'max_depth': 3})
dr.sync_thread()
t = time.perf_counter()
img = mi.render(scene, integrator=integ, spp=int(sys.argv[4]))
dr.eval(img)
dr.sync_thread()
secs = time.perf_counter() - t
jit = getattr(integ, 'stats', {}).get('jit', {})
print('FIRST ' + json.dumps({'seconds': secs, 'load_seconds': load,
                             'compiled': jit.get('compiled'), 'launches': jit.get('launches')}))
'''


def first_render(scene_file, res: int, spp: int, params: dict | None = None,
                 empty_cache: bool = False, variant: str | None = None,
                 timeout: float = 900) -> dict:
    """``{'seconds', 'load_seconds', 'compiled', 'launches'}`` of the first
    render of ``scene_file`` at ``res`` (its ``res`` parameter) and ``spp``
    in a new process: ``radiance_cache_splat`` with ``params`` (a dict for
    ``mi.load_dict``), or ``path`` at ``max_depth=3`` when ``params`` is
    None (``compiled`` and ``launches`` are then None)."""
    import mitsuba as mi
    variant = variant or mi.variant() or 'llvm_ad_rgb'
    env = dict(os.environ)
    tmp = tempfile.TemporaryDirectory() if empty_cache else None
    if tmp is not None:
        env['HOME'] = tmp.name          # Dr.Jit's kernel cache: $HOME/.drjit
    try:
        out = subprocess.run(
            [sys.executable, '-c', _SCRIPT, variant, named.travelling(scene_file, 'first_render'),
             str(res), str(spp), json.dumps(params or {})],
            env=env, capture_output=True, text=True, timeout=timeout)
    finally:
        if tmp is not None:
            tmp.cleanup()
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('FIRST ')]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f'first_render({scene_file}): the process failed '
                           f'({out.returncode}): {out.stderr[-1500:]}')
    return json.loads(lines[-1][len('FIRST '):])


def first_renders(scene_file, res: int, spp: int, params: dict) -> dict:
    """The splat's and ``path``'s first renders, with the kernels on disk and
    with an empty kernel cache: ``{'splat': {'disk': ..., 'empty': ...},
    'path': {...}}`` (seconds each).  The on-disk runs come after the
    empty-cache ones, so that the kernels they find are those a first
    render compiles."""
    out = {}
    for name, p in (('splat', params), ('path', None)):
        empty = first_render(scene_file, res, spp, p, empty_cache=True)
        first_render(scene_file, res, spp, p)            # (fill the disk cache)
        disk = first_render(scene_file, res, spp, p)
        out[name] = {'empty': empty['seconds'], 'disk': disk['seconds'],
                     'compiled': empty.get('compiled')}
    return out
