"""Converged ``path`` references, cached on disk, with their own noise.

A reference is Mitsuba's ``path`` integrator (``max_depth=3``: direct light
plus the first indirect bounce, the paper's setting) rendered as two
independent halves of ``spp / 2`` samples each.  Their mean is the
reference image; their difference measures the reference's own noise
(:meth:`Reference.noise`), which every error scored against it contains:
``E[relMSE(img, ref)] = relMSE(img, truth) + noise`` for an image
independent of the reference.

The halves are stored as EXR files whose names hash the scene file (without
its ``<integrator>`` element, which a path reference does not use), the
resolution and the settings, so sweeps, tests and benchmarks reuse them.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pathlib
import re
from dataclasses import dataclass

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


PASS_SPP = 256      # samples per pixel of one pass (one task on a cluster)


def passes(spp: int, seed: int, pass_spp: int = PASS_SPP) -> list:
    """The passes ``(spp, seed)`` of a ``path`` render of ``spp`` samples
    per pixel: fixed by the spp and the seed alone (never by a cluster)."""
    count = max(1, -(-spp // pass_spp))
    return [(min(pass_spp, spp - i * pass_spp) if spp > pass_spp else spp, seed * 100003 + i)
            for i in range(count)]


def combine(images, plan) -> np.ndarray:
    """The passes' images (float32, in ``plan``'s order) as the render's
    mean, weighted by their spp, summed in float64 in that order."""
    acc = None
    for img, (n, _) in zip(images, plan):
        img = np.asarray(img, dtype=np.float64) * n
        acc = img if acc is None else acc + img
    return (acc / sum(n for n, _ in plan)).astype(np.float32)


def render_path(scene, spp: int, max_depth: int = 3, pass_spp: int = PASS_SPP, seed: int = 0,
                show_progress: bool = False) -> np.ndarray:
    """Average of ``path`` renders totalling ``spp`` samples per pixel."""
    integrator = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    plan = passes(spp, seed, pass_spp)
    images = (np.array(mi.render(scene, integrator=integrator, spp=n, seed=s), np.float32)
              for n, s in progress(plan, desc='path reference', enabled=show_progress))
    return combine(images, plan)


_SCENES = {}        # (a worker's loaded scenes: one load per worker, not per task)


def _render_pass(scene_file: str, res: int, max_depth: int, spp: int, seed: int,
                 variant: str) -> np.ndarray:
    """One pass of a reference, on a cluster worker."""
    from .cluster import setup_worker
    setup_worker(variant)
    key = (scene_file, res)
    if key not in _SCENES:
        _SCENES.clear()
        _SCENES[key] = load_scene(scene_file, res)
    integrator = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    return np.array(mi.render(_SCENES[key], integrator=integrator, spp=spp, seed=seed),
                    np.float32)


def _halves_on_cluster(c, scene_file, res: int, spp: int, max_depth: int, parts_dir,
                       show_progress: bool) -> tuple:
    """``(halves, pass files)``: the two halves rendered pass by pass across the cluster ``c``: every
    pass finished is kept in ``parts_dir`` (a job cut short loses only the
    passes running), every pass found there is not rendered again, and the
    passes are combined in their fixed order (the image is the in-process
    one, bit for bit).  The kept passes are removed once both halves are
    written."""
    from .cluster import map_tasks
    plans = [passes(max(1, spp // 2), 1 + h) for h in (0, 1)]
    jobs = [(h, i, n, s) for h, plan in enumerate(plans) for i, (n, s) in enumerate(plan)]
    parts_dir.mkdir(parents=True, exist_ok=True)
    files = {(h, i): parts_dir / f'{h}_{i}.npy' for h, i, _, _ in jobs}
    missing = [j for j in jobs if not files[j[:2]].exists()]
    tasks = [(str(pathlib.Path(scene_file).resolve()), res, max_depth, n, s, mi.variant())
             for _, _, n, s in missing]
    for k, img in map_tasks(c, _render_pass, tasks, 'reference passes', show_progress):
        path = files[missing[k][:2]]
        tmp = path.with_suffix('.tmp.npy')
        np.save(tmp, img)
        os.replace(tmp, path)
    return [combine([np.load(files[(h, i)]) for i in range(len(plan))], plan)
            for h, plan in enumerate(plans)], list(files.values())


def noise_relmse(a, b, eps: float = 1e-2) -> float:
    """relMSE that the noise of ``(a + b) / 2`` adds to any error scored
    against it, for two independent estimates ``a`` and ``b`` of equal
    variance: ``Var[(a + b) / 2] = E[(a - b)^2] / 4`` per pixel, over the
    same denominator as :func:`mi_splat.evaluation.metrics.relmse`."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    mean = 0.5 * (a + b)
    return float(np.mean(0.25 * (a - b) ** 2 / (mean ** 2 + eps)))


@dataclass
class Reference:
    """A converged ``path`` image as two independent halves."""
    half_a: np.ndarray
    half_b: np.ndarray
    spp: int

    @property
    def image(self) -> np.ndarray:
        return (0.5 * (self.half_a.astype(np.float64) + self.half_b)).astype(np.float32)

    def noise(self) -> float:
        """The reference's own noise as relMSE (see :func:`noise_relmse`)."""
        return noise_relmse(self.half_a, self.half_b)


def scene_text_key(scene_file) -> bytes:
    """What a path reference of the scene file depends on: its text without
    comments, without its ``<integrator>`` element, and without the
    ``<default>`` parameters only that element used (a path reference does
    not depend on the integrator the scene names, nor on its settings)."""
    text = pathlib.Path(scene_file).read_text()
    text = re.sub(r'<!--.*?-->', '', text, flags=re.S)
    text = re.sub(r'<integrator\b.*?(</integrator>|/>)', '', text, flags=re.S)

    def default(match):
        return match.group(0) if f'${match.group(1)}' in text else ''
    text = re.sub(r'<default\s+name="([^"]+)"[^>]*/>', default, text)
    return '\n'.join(line.rstrip() for line in text.splitlines() if line.strip()).encode()


def reference_key(scene_file, res: int, spp: int, max_depth: int) -> str:
    meta = json.dumps({'res': res, 'spp': spp, 'max_depth': max_depth,
                       'mitsuba': mi.__version__, 'variant': mi.variant().split('_')[-1]})
    return hashlib.sha1(scene_text_key(scene_file) + meta.encode()).hexdigest()[:16]


def cached_halves(paths, render_half) -> list:
    """The images at ``paths`` (EXR files), each read where it exists, else
    rendered by ``render_half(i)`` and written there (through a temporary
    file: a render cut short leaves no half)."""
    halves = []
    for i, path in enumerate(paths):
        path = pathlib.Path(path)
        if path.exists():
            halves.append(np.array(mi.Bitmap(str(path)), dtype=np.float32))
            continue
        img = render_half(i)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix('.tmp.exr')
        mi.Bitmap(np.ascontiguousarray(img)).write(str(tmp))
        os.replace(tmp, path)
        halves.append(img)
    return halves


def reference(scene_file, res: int, spp: int = 4096, max_depth: int = 3, cache_dir=None,
              show_progress: bool = True, cluster: str | None = None) -> Reference:
    """The reference of ``scene_file`` at ``res`` (two halves of ``spp / 2``
    samples), rendered once and cached.  ``cluster`` (``'local'``,
    ``'local:N'``, ``'tcp://host:port'``: :mod:`mi_splat.cluster`) renders
    its passes across a Dask cluster; the image is the same, bit for bit."""
    if not isinstance(scene_file, (str, os.PathLike)):
        raise TypeError('reference: the scene must be named by its XML file (a scene object '
                        'cannot travel to cluster workers, nor key the cache)')
    cache_dir = pathlib.Path(cache_dir or DEFAULT_DIR)
    stem = pathlib.Path(scene_file).stem
    base = f'{stem}_{res}_path{max_depth}_{spp}spp_' \
           f'{reference_key(scene_file, res, spp, max_depth)}'
    paths = [cache_dir / f'{base}_{h}.exr' for h in 'ab']
    if cluster is not None and not all(p.exists() for p in paths):
        from .cluster import client
        with client(cluster) as c:
            halves, parts = _halves_on_cluster(c, scene_file, res, spp, max_depth,
                                               cache_dir / 'passes' / base, show_progress)
        cached_halves(paths, lambda i: halves[i])
        for part in parts:
            part.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            (cache_dir / 'passes' / base).rmdir()
    scene = None

    def render_half(i):
        nonlocal scene
        scene = scene or load_scene(scene_file, res)
        return render_path(scene, max(1, spp // 2), max_depth, seed=1 + i,
                           show_progress=show_progress)
    halves = cached_halves(paths, render_half)
    return Reference(halves[0], halves[1], spp)


def cached_reference(scene_file, res: int, spp: int = 4096, max_depth: int = 3,
                     cache_dir=None, show_progress: bool = True,
                     cluster: str | None = None) -> np.ndarray:
    """The reference image of ``scene_file`` at ``res`` (see :func:`reference`)."""
    return reference(scene_file, res, spp, max_depth, cache_dir, show_progress, cluster).image
