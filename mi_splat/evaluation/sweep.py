"""Speed against accuracy: ``radiance_cache_splat`` and ``path`` on one chart.

Every render is timed warm: a first render of each configuration compiles
its kernels (reported apart as ``compile_seconds``), then the cache is
cleared and the render is timed again.  With ``first`` each configuration
is also rendered once in a new process (``first_seconds``: what a user
waits for on a first render, the kernels on disk;
:mod:`mi_splat.evaluation.first`).  Each image is scored against a
converged ``path`` reference (``max_depth=3``) with relMSE and FLIP; every
row carries the reference's own noise (``reference_noise``) and the relMSE
less it (``relmse_net``), on which the equal-error speedups are computed.
With ``budget`` each splat configuration also gets its error budget
(:mod:`mi_splat.evaluation.budget`), in columns ``budget_<part>``.
Where ``pyoidn`` is installed, ``path`` + OIDN (:mod:`mi_splat.evaluation.
denoise`, the denoiser's time included) is rendered at the same spp as
``path``, method ``'path+oidn'``, and every splat configuration also with
``denoise=True``, method ``'splat+oidn'`` (the splat denoised with its own
G-buffer's guides, :mod:`mi_splat.denoiser`); both splat methods get
equal-error speedups over ``path`` and over ``path`` + OIDN.
"""

from __future__ import annotations

import csv
import itertools
import pathlib
import uuid
from dataclasses import dataclass, field

import mitsuba as mi
import numpy as np

from .. import named
from ..cluster import client, map_tasks, setup_worker, where, worker_scene
from ..progress import progress
from ..reference import load_scene, reference
from . import denoise
from .metrics import equal_error_time, flip, relmse
from .timing import timed_render

DENOISED = 'path+oidn'
SPLAT = 'radiance_cache_splat'
SPLAT_DENOISED = 'splat+oidn'
SPLATS = (SPLAT, SPLAT_DENOISED)

BUDGET_PARTS = ('direct', 'records', 'edges', 'interpolation')
FIELDS = ('method', 'accuracy', 'hemisphere_samples', 'spp', 'emitter_samples', 'seconds',
          'compile_seconds', 'first_seconds', 'relmse', 'reference_noise', 'relmse_net', 'flip',
          'records', 'rays', 'worker') + tuple(f'budget_{p}' for p in BUDGET_PARTS)


@dataclass
class SweepConfig:
    accuracies: tuple = (0.4, 0.3, 0.2, 0.15, 0.1)
    hemisphere_samples: tuple = (256, 1024)
    splat_spp: tuple = (1, 4)
    emitter_samples: tuple = (4, 16)
    path_spp: tuple = (4, 8, 16, 32, 64, 128, 256)
    reference_spp: int = 2048
    budget: bool = False
    first: bool = False          # each configuration's first render in a new process
    denoised: bool = True        # path + OIDN at path_spp, and the splat denoised (where
                                 # pyoidn is installed)


@dataclass
class SweepResult:
    rows: list = field(default_factory=list)
    reference: np.ndarray | None = None
    images: dict = field(default_factory=dict)   # (method, key) -> image

    def path_curve(self, method: str = 'path', worker: str | None = None):
        """``(seconds, relMSE less the noise)`` of ``method``'s rows, timed
        on ``worker`` (default: wherever the first were)."""
        rows = [r for r in self.rows if r['method'] == method]
        worker = worker or (rows[0].get('worker') if rows else None)
        return [(r['seconds'], r['relmse_net']) for r in rows if r.get('worker') == worker]

    def speedups(self):
        """Per splat row: seconds ``path`` needs for the same relMSE (less the
        reference's noise) on the row's own worker, and the ratio; the same
        against ``path`` + OIDN where the sweep has it (``oidn_seconds``,
        ``speedup_oidn``)."""
        out = []
        for r in self.rows:
            if r['method'] not in SPLATS:
                continue
            curve = self.path_curve('path', r.get('worker'))
            denoised = self.path_curve(DENOISED, r.get('worker'))
            t = equal_error_time(curve, r['relmse_net'])
            row = {**r, 'path_seconds': t, 'speedup': t / r['seconds']}
            if denoised:
                t = equal_error_time(denoised, r['relmse_net'])
                row.update(oidn_seconds=t, speedup_oidn=t / r['seconds'])
            out.append(row)
        return out


_WORKER = {}        # (a worker's reference and baseline curves: read and timed once per sweep)


def _baselines(scene, ref, noise, config: SweepConfig, keep_images: bool) -> list:
    """``path`` (and ``path`` + OIDN) at every ``config.path_spp``, timed
    warm here, scored against ``ref``; rows (with their images where kept)."""
    jobs = [('path', spp) for spp in config.path_spp]
    if config.denoised and denoise.available():
        jobs += [(DENOISED, spp) for spp in config.path_spp]
    path = mi.load_dict({'type': 'path', 'max_depth': 3})
    baselines = {'path': lambda spp, seed: timed_render(scene, path, spp, seed),
                 DENOISED: lambda spp, seed: denoise.path_denoised(scene, spp, seed=seed)}
    compiled, rows = {}, []     # (per baseline: its compile seconds)
    for method, spp in jobs:
        render = baselines[method]
        if method not in compiled:  # one kernel serves every spp: compile it once
            _, cold = render(1, 0)
            compiled[method] = max(0.0, cold - render(1, 0)[1])
        img, secs = render(spp, 2)
        row = dict(method=method, accuracy='', hemisphere_samples='', spp=spp,
                   emitter_samples='', records='', rays='')
        rows.append((_scored(row, img, secs, secs + compiled[method], ref, noise),
                     img if keep_images else None))
    return rows


def _scored(row: dict, img, secs: float, cold: float, ref, noise: float) -> dict:
    err = relmse(img, ref)
    row.update(seconds=secs, compile_seconds=max(0.0, cold - secs), relmse=err,
               reference_noise=noise, relmse_net=max(err - noise, 0.05 * noise),
               flip=flip(img, ref), worker=where())
    return row


def _point(job: str, scene_name: str, res: int, point: tuple, config: SweepConfig, cache_dir,
           keep_images: bool, variant: str) -> tuple:
    """One grid point, in this process or on a cluster worker: the splat at
    ``point`` timed (cold, then warm) and scored; and, the first time this
    process runs a point of the sweep, its own ``path`` (and ``path`` +
    OIDN) curve, so that every speedup is a ratio measured on one machine
    (``job`` names the sweep).  Returns ``(splat rows, baseline rows or
    [])``, each row with its image or ``None``: the splat, and the splat
    denoised where the sweep has it."""
    setup_worker(variant)
    key = job
    fresh = _WORKER.get('key') != key
    if fresh:
        pair = reference(scene_name, res, spp=config.reference_spp, cache_dir=cache_dir,
                         show_progress=False)
        _WORKER.update(key=key, ref=pair.image, noise=pair.noise())
    scene, ref, noise = worker_scene(scene_name, res), _WORKER['ref'], _WORKER['noise']
    baselines = _baselines(scene, ref, noise, config, keep_images) if fresh else []
    hs, spp, es, a = point
    splats = []
    for method in SPLATS if config.denoised and denoise.available() else SPLATS[:1]:
        params = {'type': 'radiance_cache_splat', 'accuracy': a, 'hemisphere_samples': hs,
                  'emitter_samples': es, 'denoise': method == SPLAT_DENOISED}
        integrator = mi.load_dict(params)
        _, cold = timed_render(scene, integrator, spp, seed=1)
        integrator.clear_cache()
        img, secs = timed_render(scene, integrator, spp, seed=2)
        st = integrator.stats
        row = dict(method=method, accuracy=a, hemisphere_samples=hs, spp=spp,
                   emitter_samples=es, records=st['records'], rays=st['rays'], params=params)
        splats.append((_scored(row, img, secs, cold, ref, noise), img if keep_images else None))
    return splats, baselines


def run_sweep(scene_file, res: int, config: SweepConfig = SweepConfig(),
              show_progress: bool = True, keep_images: bool = False,
              cache_dir=None, cluster: str | None = None) -> SweepResult:
    """Render ``scene_file`` (a file or ``'module:function'``:
    :mod:`mi_splat.named`) at ``res`` with every configuration of
    ``config``; ``cache_dir`` is where the reference is cached (default: see
    :mod:`mi_splat.reference`).  ``cluster`` (:mod:`mi_splat.cluster`): the
    reference's passes and one task per grid point across a Dask cluster;
    each worker times its own ``path`` curve, against which its points'
    speedups are measured (column ``worker``); the first renders and
    budgets run in this process, after the tasks."""
    name = named.travelling(scene_file, 'sweep')
    pair = reference(name, res, spp=config.reference_spp, cache_dir=cache_dir,
                     show_progress=show_progress, cluster=cluster)
    result = SweepResult(reference=pair.image)
    points = list(itertools.product(config.hemisphere_samples, config.splat_spp,
                                    config.emitter_samples, config.accuracies))
    job = uuid.uuid4().hex
    tasks = [(job, name, res, p, config, cache_dir, keep_images, mi.variant()) for p in points]
    splat_rows, baseline_rows = [None] * len(points), []
    with client(cluster) as c:
        for i, (splats, baselines) in map_tasks(c, _point, tasks,
                                                f'sweep {named.stem(name)}', show_progress):
            splat_rows[i] = [row for row, _ in splats]
            if keep_images:
                result.images.update({(row['method'], points[i]): img for row, img in splats})
            for b, b_img in baselines:
                baseline_rows.append(b)
                if keep_images and b['worker'] == baseline_rows[0]['worker']:
                    result.images[(b['method'], b['spp'])] = b_img
    _WORKER.clear()             # (a later sweep in this process times its own curve)
    splat_rows = [row for rows in splat_rows for row in rows]
    result.rows = splat_rows + baseline_rows
    if config.first:
        # (after the timed renders: the processes compete for the cores)
        from .first import first_render
        for row in progress(result.rows, desc='first renders', enabled=show_progress):
            params = row.get('params')
            first_render(name, res, row['spp'], params)          # (its kernels on disk)
            row['first_seconds'] = first_render(name, res, row['spp'], params)['seconds']
    if config.budget:
        # After all timed renders: a budget's rich records and supersampled
        # renders leave memory and caches that slowed the next timed render
        # by up to 2x when interleaved
        from .budget import measure
        scene = load_scene(name, res)
        for row in progress(splat_rows, desc='budgets', enabled=show_progress):
            parts = measure(scene, row['params'], pair, row['spp'], seed=2).parts
            row.update({f'budget_{p}': parts[p] for p in BUDGET_PARTS})
    return result


def write_csv(result: SweepResult, path):
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in result.rows:
            w.writerow({k: r.get(k, '') for k in FIELDS})


def plot(result: SweepResult, path=None, title: str = '', metric: str = 'relmse'):
    """Log-log chart of error against seconds, one curve per method (splat
    curves per hemisphere count, spp and emitter samples, along accuracy)."""
    import matplotlib
    if path is not None:
        matplotlib.use('Agg', force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    worker = next((r.get('worker') for r in result.rows if r['method'] == 'path'), None)
    path_rows = sorted((r for r in result.rows if r['method'] == 'path'
                        and r.get('worker') == worker), key=lambda r: r['seconds'])
    metric = 'relmse_net' if metric == 'relmse' else metric
    ax.plot([r['seconds'] for r in path_rows], [r[metric] for r in path_rows], 'k-o',
            label='path (max_depth=3), spp ' + ','.join(str(r['spp']) for r in path_rows))
    denoised = sorted((r for r in result.rows if r['method'] == DENOISED
                       and r.get('worker') == worker), key=lambda r: r['seconds'])
    if denoised:
        ax.plot([r['seconds'] for r in denoised], [r[metric] for r in denoised], 'k--^',
                mfc='none', label='path + OIDN (albedo, normal guides; denoiser timed)')
    first = all(r.get('first_seconds') for r in result.rows if r['method'] != DENOISED)
    if first and path_rows:
        ax.plot([r['first_seconds'] for r in path_rows], [r[metric] for r in path_rows], 'k:o',
                mfc='none', label='path, first render in a new process')
    groups = {}
    for r in result.rows:
        if r['method'] in SPLATS:
            groups.setdefault((r['method'] == SPLAT_DENOISED, r['hemisphere_samples'], r['spp'],
                               r['emitter_samples']), []).append(r)
    for (denoised, hs, spp, es), rows in sorted(groups.items()):
        rows = sorted(rows, key=lambda r: -r['accuracy'])
        line, = ax.plot([r['seconds'] for r in rows], [r[metric] for r in rows],
                        '--D' if denoised else '-s',
                        label=f"splat{' + OIDN' if denoised else ''} {hs} rays/record, "
                              f"{spp} spp x {es} light samples")
        if first:
            ax.plot([r['first_seconds'] for r in rows], [r[metric] for r in rows], ':s',
                    mfc='none', color=line.get_color(), label='  (first render, new process)')
        for r in rows:
            ax.annotate(f"a={r['accuracy']}", (r['seconds'], r[metric]), fontsize=6,
                        textcoords='offset points', xytext=(3, 3))
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('seconds (warm; dotted: first render in a new process)' if first
                  else 'seconds (warm)')
    ax.set_ylabel({'relmse_net': 'relMSE less the reference\'s noise',
                   'flip': 'mean FLIP'}[metric])
    ax.set_title(title or 'error against time')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def summary(result: SweepResult) -> str:
    noise = result.rows[0]['reference_noise'] if result.rows else 0.0
    lines = [f'relMSE against the reference; its own noise ({noise:.2e}) is subtracted '
             'for the equal-error speedups',
             f"{'method':<22}{'a':>6}{'rays':>6}{'spp':>5}{'light':>6}{'sec':>8}"
             f"{'relMSE':>10}{'FLIP':>8}{'records':>9}{'path s':>9}{'speedup':>9}"
             f"{'OIDN s':>9}{'speedup':>9}"]
    for r in result.speedups():
        oidn = f"{r['oidn_seconds']:>9.2f}{r['speedup_oidn']:>8.1f}x" if 'oidn_seconds' in r \
            else ''
        lines.append(f"{r['method']:<22}{r['accuracy']:>6}{r['hemisphere_samples']:>6}"
                     f"{r['spp']:>5}{r['emitter_samples']:>6}{r['seconds']:>8.2f}"
                     f"{r['relmse']:>10.2e}{r['flip']:>8.4f}{r['records']:>9}"
                     f"{r['path_seconds']:>9.2f}{r['speedup']:>8.1f}x{oidn}")
    for r in result.rows:
        if r['method'] in ('path', DENOISED):
            lines.append(f"{r['method']:<22}{'':>6}{'':>6}{r['spp']:>5}{'':>6}{r['seconds']:>8.2f}"
                         f"{r['relmse']:>10.2e}{r['flip']:>8.4f}")
    return '\n'.join(lines)
