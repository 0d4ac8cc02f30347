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
import time
from dataclasses import dataclass

import mitsuba as mi
import numpy as np

from . import named
from .io import read_exr_rgb, write_exr
from .progress import progress

DEFAULT_DIR = pathlib.Path(os.environ.get(
    'MI_SPLAT_CACHE', pathlib.Path.home() / '.cache' / 'mi_splat')) / 'references'


def load_scene(name, res: int | None = None, **params):
    """Load a scene named by file or by function (:func:`mi_splat.named.load`),
    passing ``res`` (and any other ``<default>`` parameters) when given."""
    return named.load(name, res, **params)


MAX_PASS_SPP = 256          # samples per pixel of one render call at most
PASS_SAMPLES = 1 << 22      # samples of one render call at most (its wavefront's memory)
CHUNK_SAMPLES = 1 << 24     # samples of one chunk of passes: one task on a cluster


def pass_spp(pixels: int) -> int:
    """Samples per pixel of one pass of an image of ``pixels``: the largest
    power of two that keeps a pass within :data:`PASS_SAMPLES` samples and
    :data:`MAX_PASS_SPP`."""
    k = max(1, min(MAX_PASS_SPP, PASS_SAMPLES // max(1, pixels)))
    return 1 << (k.bit_length() - 1)


def passes(spp: int, seed: int, per_pass: int = MAX_PASS_SPP) -> list:
    """The passes ``(spp, seed)`` of a ``path`` render of ``spp`` samples
    per pixel, ``per_pass`` each (the last one the rest)."""
    count = max(1, -(-spp // per_pass))
    return [(min(per_pass, spp - i * per_pass) if spp > per_pass else spp, seed * 100003 + i)
            for i in range(count)]


def chunks(spp: int, seed: int, pixels: int) -> list:
    """The passes of a render of ``spp`` samples per pixel over ``pixels``,
    in runs of at most :data:`CHUNK_SAMPLES` samples (at least one pass):
    fixed by the spp, the seed and the image size, never by a cluster (the
    chunk size is chosen in ``docs/cluster.md``)."""
    plan = passes(spp, seed, pass_spp(pixels))
    per = max(1, CHUNK_SAMPLES // (pixels * plan[0][0]))
    return [plan[i:i + per] for i in range(0, len(plan), per)]


def film_pixels(scene) -> int:
    w, h = scene.sensors()[0].film().crop_size()
    return int(w) * int(h)


def render_chunk(scene, integrator, chunk) -> np.ndarray:
    """The sum ``sum(n * image)`` of the chunk's passes ``(n, seed)``, in
    their order, in float64 (exact: a float32 image times an spp of at most
    2^8 fits float64's mantissa)."""
    acc = None
    for n, seed in chunk:
        img = np.array(mi.render(scene, integrator=integrator, spp=n, seed=seed), np.float64)
        acc = img * n if acc is None else acc + img * n
    return acc


def render_path(scene, spp: int, max_depth: int = 3, seed: int = 0,
                show_progress: bool = False) -> np.ndarray:
    """Average of ``path`` renders totalling ``spp`` samples per pixel: its
    chunks' sums (:func:`chunks`) added in their order, as on a cluster."""
    integrator = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    acc = None
    for chunk in progress(chunks(spp, seed, film_pixels(scene)), desc='path reference',
                          enabled=show_progress):
        part = render_chunk(scene, integrator, chunk)
        acc = part if acc is None else acc + part
    return (acc / spp).astype(np.float32)


def _render_chunk(scene_name: str, res: int, max_depth: int, chunk: list,
                  variant: str) -> np.ndarray:
    """One chunk of a reference, on a cluster worker."""
    from .cluster import setup_worker, worker_scene
    setup_worker(variant)
    integrator = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    return render_chunk(worker_scene(scene_name, res), integrator, chunk)


class _Fold:
    """One half's chunk sums added in their order while they arrive in any
    order, kept in ``folder`` so that a job cut short resumes: each chunk
    as it arrives (``<half>_<i>.npy``), and every ``every`` seconds the
    sum of the chunks in order so far (``fold_<half>_<next>.npy``, named by
    ``fold_<half>.json``), which replaces the chunks it holds."""

    def __init__(self, folder: pathlib.Path, half: int, count: int, every: float = 10.0):
        self.folder, self.half, self.count, self.every = folder, half, count, every
        self.state = folder / f'fold_{half}.json'
        self.next, self.acc, self.file = 0, None, None
        if self.state.exists():
            saved = json.loads(self.state.read_text())
            self.next, self.file = saved['next'], folder / saved['file']
            self.acc = np.load(self.file)
        for i in range(self.next):      # (folded before a job was cut short)
            self._chunk(i).unlink(missing_ok=True)
        self.folded, self.saved_at = [], time.monotonic()

    def _chunk(self, i: int) -> pathlib.Path:
        return self.folder / f'{self.half}_{i}.npy'

    def todo(self) -> list:
        return [i for i in range(self.next, self.count) if not self._chunk(i).exists()]

    def add(self, i: int, part: np.ndarray):
        _save(self._chunk(i), part)
        while self.next < self.count and self._chunk(self.next).exists():
            part = np.load(self._chunk(self.next))
            self.acc = part if self.acc is None else self.acc + part
            self.folded.append(self._chunk(self.next))
            self.next += 1
        if self.next == self.count or time.monotonic() - self.saved_at > self.every:
            self.save()

    def save(self):
        if not self.folded:
            return
        file = self.folder / f'fold_{self.half}_{self.next}.npy'
        _save(file, self.acc)
        tmp = self.state.with_suffix('.tmp')
        tmp.write_text(json.dumps({'next': self.next, 'file': file.name}))
        os.replace(tmp, self.state)
        for old in self.folded + ([self.file] if self.file else []):
            old.unlink(missing_ok=True)
        self.file, self.folded, self.saved_at = file, [], time.monotonic()

    def files(self) -> list:
        return [self.state] + ([self.file] if self.file else [])


def _save(path: pathlib.Path, array):
    tmp = path.with_suffix('.tmp.npy')
    np.save(tmp, array)
    os.replace(tmp, path)


def _halves_in_chunks(c, scene_name: str, res: int, spp: int, max_depth: int, parts_dir,
                      show_progress: bool) -> tuple:
    """``(halves, files kept)``: the two halves rendered chunk by chunk, in
    this process (``c`` is None) or across the cluster ``c``, added in their
    fixed order (the image is the same bit for bit either way), kept in
    ``parts_dir`` as they arrive (:class:`_Fold`: a job cut short loses only
    the chunks running, and what is there is not rendered again); the files
    are to be removed once both halves are written."""
    from .cluster import map_tasks, worker_scene
    pixels = film_pixels(worker_scene(scene_name, res) if c is None
                         else load_scene(scene_name, res))
    plans = [chunks(max(1, spp // 2), 1 + h, pixels) for h in (0, 1)]
    parts_dir.mkdir(parents=True, exist_ok=True)
    folds = [_Fold(parts_dir, h, len(plan)) for h, plan in enumerate(plans)]
    jobs = [(h, i) for h, fold in enumerate(folds) for i in fold.todo()]
    tasks = [(scene_name, res, max_depth, plans[h][i], mi.variant()) for h, i in jobs]
    for k, part in map_tasks(c, _render_chunk, tasks, 'reference chunks', show_progress):
        folds[jobs[k][0]].add(jobs[k][1], part)
    return [(f.acc / max(1, spp // 2)).astype(np.float32) for f in folds], \
        [p for f in folds for p in f.files()]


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
    if named.is_function(scene_file):
        return named.function_key(scene_file)
    text = pathlib.Path(scene_file).read_text()
    text = re.sub(r'<!--.*?-->', '', text, flags=re.S)
    text = re.sub(r'<integrator\b.*?(</integrator>|/>)', '', text, flags=re.S)

    def default(match):
        return match.group(0) if f'${match.group(1)}' in text else ''
    text = re.sub(r'<default\s+name="([^"]+)"[^>]*/>', default, text)
    return '\n'.join(line.rstrip() for line in text.splitlines() if line.strip()).encode()


def reference_key(scene_file, res: int, spp: int, max_depth: int) -> str:
    meta = json.dumps({'res': res, 'spp': spp, 'max_depth': max_depth,
                       'mitsuba': mi.__version__, 'variant': mi.variant().split('_')[-1],
                       'plan': 2})     # (2: passes sized by the image, in chunks)
    return hashlib.sha1(scene_text_key(scene_file) + meta.encode()).hexdigest()[:16]


def cached_halves(paths, render_half) -> list:
    """The images at ``paths`` (EXR files), each read where it exists, else
    rendered by ``render_half(i)`` and written there (through a temporary
    file: a render cut short leaves no half)."""
    halves = []
    for i, path in enumerate(paths):
        path = pathlib.Path(path)
        if path.exists():
            halves.append(read_exr_rgb(path))
            continue
        img = render_half(i)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix('.tmp.exr')
        write_exr(tmp, img)
        os.replace(tmp, path)
        halves.append(img)
    return halves


def reference(scene_file, res: int, spp: int = 4096, max_depth: int = 3, cache_dir=None,
              show_progress: bool = True, cluster: str | None = None) -> Reference:
    """The reference of ``scene_file`` at ``res`` (two halves of ``spp / 2``
    samples), rendered once and cached, chunk by chunk (:func:`chunks`; a
    job cut short resumes from the chunks on disk).  ``cluster``
    (``'local'``, ``'local:N'``, ``'tcp://host:port'``:
    :mod:`mi_splat.cluster`) renders its chunks across a Dask cluster; the
    image is the same, bit for bit."""
    name = named.travelling(scene_file, 'reference')     # (a name also keys the cache)
    cache_dir = pathlib.Path(cache_dir or DEFAULT_DIR)
    base = f'{named.stem(name)}_{res}_path{max_depth}_{spp}spp_' \
           f'{reference_key(name, res, spp, max_depth)}'
    paths = [cache_dir / f'{base}_{h}.exr' for h in 'ab']
    if all(p.exists() for p in paths):
        return Reference(*(read_exr_rgb(p) for p in paths), spp)
    from .cluster import client
    with client(cluster) as c:
        made, parts = _halves_in_chunks(c, name, res, spp, max_depth,
                                        cache_dir / 'passes' / base, show_progress)
    halves = cached_halves(paths, lambda i: made[i])
    for part in parts:
        part.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        (cache_dir / 'passes' / base).rmdir()
    return Reference(halves[0], halves[1], spp)


def cached_reference(scene_file, res: int, spp: int = 4096, max_depth: int = 3,
                     cache_dir=None, show_progress: bool = True,
                     cluster: str | None = None) -> np.ndarray:
    """The reference image of ``scene_file`` at ``res`` (see :func:`reference`)."""
    return reference(scene_file, res, spp, max_depth, cache_dir, show_progress, cluster).image
