"""Algorithm 2 of the paper, once, over kinds of record.

:func:`render_samples` renders every sample of a film:

1. a G-buffer of every image sample by ray casting (:mod:`mi_splat.gbuffer`);
2. the records already in each kind's cache are splatted (Algorithm 1) onto
   that kind's splat buffer;
3. placement passes add records where no record of a kind covers a sample it
   serves (Eq. 10), compute them and splat them (:mod:`mi_splat.placement`);
4. each buffer is normalised (Eq. 1) into outgoing radiance by its kind,
   and combined with the direct light and visible emission
   (:mod:`mi_splat.direct`) and the traced glossy lobes.

It knows the kinds (:mod:`mi_splat.kinds`) only by their interface, and
returns per-sample layers, which :mod:`mi_splat.develop` turns into images,
and the render's :class:`RenderStats`.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypedDict

import drjit as dr
import mitsuba as mi

from . import direct, gbuffer, hsh, jit, placement, traced
from .gbuffer import SampleGrid
from .hemisphere import RecordPoints, RecordSettings
from .lights import LightRouting
from .splat import TILE, SplatBuffer, SplatTarget, SplatWork
from .strata import PixelStrata


class RenderStats(TypedDict):
    """``integrator.stats``: what the last render did."""
    records: int                # irradiance records in the cache after the render
    new_records: int            # ... added by it
    radiance_records: int       # radiance records in the cache after the render
    new_radiance_records: int   # ... added by it
    passes: int                 # placement passes
    uncovered: int              # served samples no record covers (bounds, budgets)
    converged: bool             # uncovered == 0
    covered: float              # fraction of the served samples covered
    rays: int                   # rays cast: camera, direct light, records, traced
    hemisphere_samples: int     # rays per record
    samples: int                # image samples (the G-buffer's entries)
    lights: list                # per emitter: type, route, reason (mi_splat.lights)
    splat_pairs: int            # (record, sample) pairs enumerated by the splat
    harmonics: dict             # glossy materials, HSH order, coefficients, pair counts
    seconds: dict               # per stage (StageTimer.STAGES) and 'total'
    invalid_samples: int        # samples (and direct-light rays) with NaN or negative light
    direct_refined: int         # pixels whose direct light got more rays (direct_refine)
    direct_light_only: int      # direct-light rays estimated by light samples alone: diffuse
                                # lobes far from every emitter (no BSDF sample)
    direct_supersampling: int   # the direct light's camera rays per sample (its 'auto' resolved)
    bands: int                  # bands of rows the film was rendered in (band_samples)
    clamped: dict               # per kind: new records whose radius hit the 'min' or 'max' bound
    estimator: str              # 'splat', or 'path' where no surface gets records (served_anywhere)
    reuse: dict                 # kept: whether the render reused the records; reason; edited:
                                # the scene's parameters edited since the render before


def join_stats(parts: list) -> dict:
    """The stats of a render made in bands: counts summed, the caches'
    sizes and coverage of the end, stage times summed."""
    if len(parts) == 1:
        return {**parts[0], 'bands': 1}
    last = parts[-1]
    out = dict(last)
    for key in ('new_records', 'new_radiance_records', 'uncovered', 'rays', 'samples',
                'splat_pairs', 'invalid_samples', 'direct_refined', 'direct_light_only'):
        out[key] = sum(p[key] for p in parts)
    out['passes'] = max(p['passes'] for p in parts)
    out['converged'] = out['uncovered'] == 0
    served = sum(p['samples'] for p in parts)
    out['covered'] = sum(p['covered'] * p['samples'] for p in parts) / max(served, 1)
    out['seconds'] = {k: sum(p['seconds'][k] for p in parts) for k in last['seconds']}
    out['clamped'] = {kind: {b: sum(p['clamped'].get(kind, {}).get(b, 0) for p in parts)
                             for b in ('min', 'max')} for kind in last['clamped']}
    out['bands'] = len(parts)
    return out


class StageTimer:
    """Wall-clock seconds per stage.  Dr.Jit launches kernels asynchronously:
    with ``sync`` the device is synchronised at each stage's end, so that a
    stage's time is its own (a little slower overall); without, only
    ``'total'`` is meaningful.  With a ``log`` (:class:`mi_splat.jit.KernelLog`)
    each stage's kernels are attributed to it (those between stages to
    ``'other'``)."""

    STAGES = ('tables', 'gbuffer', 'pick', 'records', 'splat', 'radiance_records',
              'radiance_splat', 'direct', 'traced', 'compose', 'denoise', 'develop')

    def __init__(self, sync: bool = True, log=None):
        self.sync, self.log = sync, log
        self.t0 = time.perf_counter()
        self.acc = dict.fromkeys(self.STAGES, 0.0)
        self.depth = 0

    @contextmanager
    def __call__(self, name):
        t = time.perf_counter()
        if self.log is not None and self.depth == 0:
            self.log.harvest('other')
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
            if self.sync:
                dr.sync_thread()
            self.acc[name] += time.perf_counter() - t
            if self.log is not None and self.depth == 0:
                self.log.harvest(name)

    def seconds(self):
        dr.sync_thread()
        return {**self.acc, 'total': time.perf_counter() - self.t0}


@dataclass
class SceneContext:
    """What the stages need to know of a scene, built once per scene
    (``RadianceCacheSplatIntegrator.bound``)."""
    scene: mi.Scene
    routing: LightRouting       # where each emitter's light goes
    materials: object           # mi_splat.brdf.GlossyMaterials
    record_settings: RecordSettings
    path: object = None         # Mitsuba's `path` for bounces beyond the first (max_depth > 3)
    served: bool = True         # a surface of the scene may receive records (served_anywhere)


def served_anywhere(shapes, materials) -> bool:
    """Whether any of ``shapes`` may get records: a BSDF with a diffuse
    reflection lobe (irradiance records) or a cached glossy one (radiance
    records), or a shape whose BSDF Python cannot see (an instance).  Where
    none does, every pixel's light is traced and Mitsuba's ``path`` is its
    cheapest correct estimator."""
    if materials is not None and materials.cached:
        return True
    for shape in shapes:
        bsdf = shape.bsdf()
        if shape.class_name() == 'Instance' or bsdf is None or \
                mi.has_flag(bsdf.flags(), mi.BSDFFlags.DiffuseReflection):
            return True
    return False


class KindRun:
    """One kind of record during one render: its splat buffer, the samples it
    serves and the records it may still add; what placement works with."""

    def __init__(self, kind, scene, target: SplatTarget, timer, seed: int, settings,
                 counters=None):
        self.kind, self.scene, self.target, self.timer = kind, scene, target, timer
        self.counters = counters if counters is not None else jit.Counters()
        self.seed = int(seed)
        self.cached = len(kind.cache)
        self.buffer = SplatBuffer(target.grid.count)
        self.served = kind.serves(target.gb)    # (the samples placement must cover)
        self.max_new = max(0, settings.max_records - self.cached)
        self.work = SplatWork()
        self.made = []          # this render's records so far

    def release(self):
        """Free the splat buffer and the G-buffer (what the stages after
        placement do not read); the served mask and the counters stay."""
        self.buffer = self.target = None

    def splat(self, records, prepared: bool = False):
        """Splat ``records`` (``prepared``: by the kind's ``prepare``)."""
        with self.timer(self.kind.stages[1]):
            work = self.kind.apply(records, self.target, self.buffer, self.counters) \
                if prepared else self.kind.splat(records, self.target, self.buffer, self.counters)
            self.work = self.work + work

    def uncovered(self) -> mi.Bool:
        return self.kind.weighting.uncovered(self.buffer, self.served)

    def add(self, points, pass_index: int):
        """Compute records at ``points`` and splat them: ``(records, rays)``.
        Seeded by the render's seed and the cache's state, so that a render
        is reproducible and its passes are independent."""
        with self.timer(self.kind.stages[0]):
            key = (self.seed, self.cached, pass_index) + self.kind.seed_tag
            records, rays = self.kind.compute(self.scene, points, hash(key) & 0x7FFFFFFF,
                                              counters=self.counters)
            # (the records are computed in the kernel of their splat boxes)
            prepared = self.kind.prepare(records, self.target, self.counters)
        self.splat(prepared, prepared=True)
        pad = getattr(records, 'pad', 0)
        if pad:                 # (the records computed only to keep arrays two wide)
            records = records.gather(dr.arange(mi.UInt32, len(records) - pad))
        self.made.append(records)
        return records, rays

    def concat(self, parts):
        return self.kind.cache.RECORDS.concat(parts)


def render_samples(ctx: SceneContext, kinds: list, settings, sensor, sampler, grid,
                   seed: int, timer: StageTimer, output, budget: int | None = None):
    """Algorithm 2 over every sample of ``grid`` (the film of ``sensor``, or
    a band of it: :func:`prepare`) with ``kinds`` of record (none: no
    cached light), developed into ``output``'s rows
    (:class:`mi_splat.develop.Output`, which names the layers to make).
    Returns the :class:`RenderStats`.  ``budget`` bounds the new records of
    all kinds together (progressive frames)."""
    scene = ctx.scene
    # glossy lobes the records serve, cached or traced
    glossy = bool(kinds) and bool(ctx.materials.materials)

    materials = ctx.materials if glossy else None
    # (a lean G-buffer: record points are completed at the picks)
    lean = bool(kinds)

    def points(index):
        """The record points of samples ``index`` of the lean G-buffer."""
        ray, _, _ = gbuffer.camera_rays(sensor, grid, strata(grid, seed, 1, index), index=index)
        return RecordPoints(*gbuffer.record_points(gb, ray, index), make=points, index=index)

    counters = jit.Counters()
    with timer('gbuffer'):                                            # Step 1
        gb = gbuffer.build(scene, sensor, sampler, grid, materials=materials,
                           strata=strata(grid, seed, 1),
                           rays=glossy, lean=lean,
                           evaluate=False)
        target = SplatTarget.of(gb, sensor, grid, evaluate=False)
        for k in kinds:
            counters.add(f'{k.name}_served', 1, k.serves(gb))
        gb.eval()                   # (one kernel: the G-buffer, its tiles, the served samples)
    runs = [KindRun(k, scene, target, timer, seed, settings, counters) for k in kinds]
    for run in runs:                                                  # Step 2
        run.splat(run.kind.cache.records)
    placed = _place(settings, gb, grid, runs, timer, budget,           # Steps 3, 4
                    points if lean else None) if runs else []
    for run, result in zip(runs, placed):
        run.kind.cache.append(result.records, run.kind.accuracy)
    holes = budget is not None or any(r.uncovered for r in placed)
    with timer('compose'):
        cached = _cached_light(gb, grid, runs, output.names, holes)   # Eq. (1) per kind
    # What only records and splats read of the G-buffer is freed before the
    # direct light's wavefront (the cached light reads the splat buffers,
    # the reflectances and masks when it is developed)
    for run in runs:
        run.release()
    del target
    gb = gb.keep('pos', 'hit', 'weight', 'o', 'd', 'traced', 'whole', 'rho', 'valid', 'mat',
                 *(('n',) if 'normal' in output.names else ()))

    with timer('direct'):
        Ld = _direct(ctx, settings, sensor, grid, seed, counters)
    with timer('traced'):
        Lt, traced_rays = traced.traced_light(ctx, settings, kinds, sampler, gb, glossy)
    with timer('compose'):
        # combine, and develop into the output's rows (one kernel with a box filter)
        layers = _compose(gb, cached, Ld, Lt, output.names)
        _drop_invalid(layers, counters)
        output.put_band(grid, gb, layers, Ld)

    stats = _stats(ctx, settings, runs, placed, grid, traced_rays, Ld.refined, timer, glossy,
                   counters.read())
    if stats['invalid_samples']:
        mi.Log(mi.LogLevel.Warn,
               f'radiance_cache_splat: {stats["invalid_samples"]} samples with non-finite or '
               'negative light (a BSDF, emitter or texture gives NaN or negative values); '
               'set to zero')
    return stats


# =============================================================================
#                                   Stages
# =============================================================================

def prepare(sensor, seed, spp, max_samples: int):
    """The sample grid of the sensor's film, cut into bands of at most
    ``max_samples`` samples, each with a seeded clone of the sensor's
    sampler: ``[(sampler, grid), ...]``."""
    film = sensor.film()
    proto = sensor.sampler().clone()
    if spp != 0:
        proto.set_sample_count(spp)
    spp = proto.sample_count()
    proto.set_samples_per_wavefront(spp)
    bands = SampleGrid.of(film, spp).bands(max_samples)
    out = []
    for i, grid in enumerate(bands):
        sampler = proto.clone() if i else proto
        band_seed = int(seed) if i == 0 else hash((int(seed), i)) & 0xFFFFFFFF
        sampler.seed(dr.opaque(mi.UInt32, band_seed & 0xFFFFFFFF), grid.count)
        out.append((sampler, grid))
    return out


def strata(grid, seed, per_sample, index=None):
    """Stratified points over each pixel, per render seed, for ``per_sample``
    estimates per sample of ``grid`` (indexed over the whole film, so that
    bands do not repeat each other's patterns); with ``index``, of those
    samples only (``per_sample`` 1)."""
    lane = dr.arange(mi.UInt32, grid.count * per_sample) if index is None else mi.UInt32(index)
    if grid.first:
        lane += grid.dev.first * per_sample
    return PixelStrata(lane, grid.spp * per_sample, direct._seed_of(seed))


def _place(settings, gb, grid, runs, timer, budget=None, points=None):
    if settings.placement == 'parallel':
        placed = placement.place_parallel(gb, grid, runs, start_cell=settings.max_radius,
                                          max_passes=settings.max_passes, timer=timer,
                                          budget=budget, min_cell=max(
                                              1.0, settings.min_cell * settings.min_radius),
                                          points=points)
    else:
        placed = placement.place_sequential(gb, grid, runs, points)
    left = sum(p.uncovered for p in placed)
    if left > 0 and budget is None:
        mi.Log(mi.LogLevel.Warn,
               f'radiance_cache_splat: {left} samples left without a record '
               f'(max_records={settings.max_records}, max_passes={settings.max_passes}); '
               'their indirect light is estimated from covered samples nearby')
    return placed


def _direct(ctx, settings, sensor, grid, seed, counters) -> direct.ImageDirect:
    """Visible emission and direct light (times the sensor's weight), each
    emitter by its route (:func:`mi_splat.direct.direct_stage`)."""
    routing = ctx.routing if settings.max_depth != 1 else LightRouting.none()
    return direct.direct_stage(ctx.scene, sensor, grid, routing,
                               settings.direct_supersampling,
                               settings.emitter_samples, settings.bsdf_samples,
                               settings.hide_emitters, settings.direct_refine, seed, counters,
                               settings.direct_filter)


def _cached_light(gb, grid, runs, names=None, holes=True) -> dict:
    """Each kind's normalised buffer as outgoing radiance (Eq. 1, Eq. 6 for
    irradiance, Eq. 9 for radiance records): ``diffuse`` and ``glossy``;
    and, where the layers ``names`` (default all) ask for them, the
    normalised irradiance and the weight sums.  ``holes``: whether some
    served sample may be uncovered (hole-filled)."""
    cached, layers = {}, {}
    for run in runs:
        L, normalised = run.kind.outgoing(run.buffer, gb, grid, holes)
        cached[run.kind.layer] = cached[run.kind.layer] + L if run.kind.layer in cached else L
        layers.update(run.kind.layers(run.buffer, normalised))
    for name, zero in (('diffuse', mi.Color3f(0.0)), ('glossy', mi.Color3f(0.0)),
                       ('irradiance', mi.Color3f(0.0)),
                       ('weight', dr.zeros(mi.Float, grid.count))):
        value = cached.get(name, layers.get(name, zero))
        if name in ('diffuse', 'glossy') or names is None or name in names:
            cached[name] = value
    if holes:
        dr.eval(*cached.values())       # (the hole filling reads across the image)
    return cached


def _compose(gb, cached, Ld, Lt, names) -> dict:
    """The cached light (:func:`_cached_light`), the traced lobes ``Lt`` and
    the direct light where it is per sample (``Ld.sample``: already
    weighted), as the per-sample layers ``names``, weighted by the sensor's
    sampling weight (unevaluated: the development evaluates what it reads)."""
    glossy = cached['glossy'] + Lt
    indirect = cached['diffuse'] + glossy
    direct_light = Ld.sample if Ld.sample is not None else mi.Color3f(0.0)
    layers = {'rgb': direct_light + indirect * gb.weight, 'direct': direct_light,
              'indirect': indirect * gb.weight, 'glossy': glossy * gb.weight,
              **{k: cached[k] for k in ('irradiance', 'weight') if k in cached}}
    if 'albedo' in names:
        layers['albedo'] = gb.rho
    if 'normal' in names:
        layers['normal'] = dr.select(gb.hit, gb.n, 0.0)
    return {k: v for k, v in layers.items() if k == 'rgb' or k in names}


def _drop_invalid(layers, counters):
    """Samples whose light is not finite or negative (a BSDF or texture that
    gives NaN or negative values): counted (``invalid_samples``, reported
    once per render), and set to zero so that the image's filter does not
    spread them (unevaluated: in the kernel that develops them)."""
    bad = mi.Bool(False)
    for c in layers['rgb']:
        bad |= ~dr.isfinite(c) | (c < 0)
    counters.add('invalid_samples', 1, bad)
    for name in ('rgb', 'direct', 'indirect', 'glossy', 'irradiance'):
        if name in layers:
            layers[name] = dr.select(bad, 0.0, layers[name])


def _stats(ctx, settings, runs, placed, grid, traced_rays, refined, timer,
           glossy, counts: dict) -> RenderStats:
    """The render's :class:`RenderStats`; ``counts``: the render's device
    counters (:class:`mi_splat.jit.Counters`), read once."""
    counted = {'records': 0, 'new_records': 0, 'radiance_records': 0, 'new_radiance_records': 0}
    for run in runs:
        total, new = run.kind.counts
        counted[total], counted[new] = len(run.kind.cache), len(run.kind.cache) - run.cached
    results = list(placed) or [placement.PlacementResult(None, 0, 0, 0)]
    uncovered = sum(r.uncovered for r in results)
    served = sum(counts.get(f'{run.kind.name}_served', 0) for run in runs)
    # per direct-light camera ray: itself and its light rays; the direct
    # rays of a sample, and those a refined pixel's samples add
    per_ray = direct.direct_rays(ctx.routing, 1, settings.emitter_samples,
                                 settings.bsdf_samples) if settings.max_depth != 1 else 1
    D = settings.direct_supersampling
    direct_total = per_ray * (D * grid.count + refined * grid.spp * D * (direct.REFINE_FACTOR - 1))
    light_only = counts.get('direct_light_only', 0)
    direct_total -= light_only * settings.bsdf_samples
    record_rays = sum(r.rays + counts.get(f'{run.kind.name}_hits', 0) * run.kind.hit_rays
                      for run, r in zip(runs, placed))
    harmonics = {'order': 0, 'candidate_pairs': 0, 'flat_pairs': 0, 'tilted_pairs': 0}
    for run in runs:
        harmonics.update(run.kind.harmonics(run.work))
    clamped = {run.kind.name: {b: counts.get(f'{run.kind.name}_clamped_{b}', 0)
                               for b in ('min', 'max')} for run in runs}
    return RenderStats(
        estimator='splat', clamped=clamped,
        **counted,
        passes=max(r.passes for r in results), uncovered=uncovered, converged=uncovered == 0,
        covered=1.0 - uncovered / served if served else 1.0,
        rays=grid.count + direct_total + record_rays + traced_rays,
        direct_refined=refined, direct_supersampling=D, direct_light_only=light_only,
        hemisphere_samples=ctx.record_settings.strat.count,
        samples=grid.count, lights=ctx.routing.summary(),
        splat_pairs=counts.get('splat_tiles', 0) * TILE * TILE * grid.spp,
        invalid_samples=counts.get('invalid_samples', 0),
        harmonics={
            'materials': ctx.materials.summary() if ctx.materials else [],
            'coefficients': hsh.count(ctx.materials.order) if glossy else 0, **harmonics},
        seconds=timer.seconds())
