"""Converged ``path`` references, cached on disk.

A reference is Mitsuba's ``path`` integrator (``max_depth=3``: direct light
plus the first indirect bounce, the paper's setting) rendered in independent
passes and averaged.  It is stored as an EXR file whose name is a hash of the
scene file's contents, the resolution and the settings, so sweeps, tests and
benchmarks reuse it.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib

import mitsuba as mi
import numpy as np

from .progress import progress

DEFAULT_DIR = pathlib.Path(os.environ.get(
    'MI_SPLAT_CACHE', pathlib.Path.home() / '.cache' / 'mi_splat')) / 'references'


def load_scene(path, res: int | None = None, **params):
    """Load a scene file, passing ``res`` (and any other XML ``<default>``
    parameters) when given."""
    args = {k: v for k, v in params.items() if v is not None}
    if res is not None:
        args['res'] = res
    return mi.load_file(str(path), **args)


def render_path(scene, spp: int, max_depth: int = 3, pass_spp: int = 256, seed: int = 0,
                show_progress: bool = False) -> np.ndarray:
    """Average of ``path`` renders totalling ``spp`` samples per pixel."""
    integrator = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    passes = max(1, -(-spp // pass_spp))
    acc = None
    for i in progress(range(passes), desc='path reference', enabled=show_progress):
        n = min(pass_spp, spp - i * pass_spp) if spp > pass_spp else spp
        img = np.array(mi.render(scene, integrator=integrator, spp=n,
                                 seed=seed * 100003 + i), dtype=np.float64) * n
        acc = img if acc is None else acc + img
    return (acc / spp).astype(np.float32)


def reference_key(scene_file, res: int, spp: int, max_depth: int) -> str:
    text = pathlib.Path(scene_file).read_bytes()
    meta = json.dumps({'res': res, 'spp': spp, 'max_depth': max_depth,
                       'mitsuba': mi.__version__, 'variant': mi.variant().split('_')[-1]})
    return hashlib.sha1(text + meta.encode()).hexdigest()[:16]


def cached_reference(scene_file, res: int, spp: int = 4096, max_depth: int = 3,
                     cache_dir=None, show_progress: bool = True) -> np.ndarray:
    """The reference of ``scene_file`` at ``res``, rendered once and cached."""
    cache_dir = pathlib.Path(cache_dir or DEFAULT_DIR)
    stem = pathlib.Path(scene_file).stem
    path = cache_dir / f'{stem}_{res}_path{max_depth}_{spp}spp_' \
                       f'{reference_key(scene_file, res, spp, max_depth)}.exr'
    if path.exists():
        return np.array(mi.Bitmap(str(path)), dtype=np.float32)
    scene = load_scene(scene_file, res)
    img = render_path(scene, spp, max_depth, show_progress=show_progress)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp.exr')
    mi.Bitmap(img).write(str(tmp))
    os.replace(tmp, path)
    return img
