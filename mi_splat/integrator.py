"""The ``radiance_cache_splat`` integrator: Radiance Cache Splatting
(Gautron, Krivanek, Bouatouch, Pattanaik, EGSR 2005) as a Mitsuba 3 plugin."""

from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager

import drjit as dr
import mitsuba as mi
import numpy as np

from . import direct, gbuffer, hemisphere, hsh, lights, placement, radiance_splat, splat
from .brdf import GlossyMaterials
from .develop import develop_image, to_film
from .gbuffer import SampleGrid
from .lights import LightRouting
from .strata import PixelStrata
from .records import RadianceCache, RadianceRecordSet, RecordCache

VARIANT = mi.variant()   # the variant this module's class was defined for


class RadianceCacheSplatIntegrator(mi.SamplingIntegrator):
    r"""
    .. _integrator-radiance_cache_splat:

    Radiance cache splatting (:monosp:`radiance_cache_splat`)
    ---------------------------------------------------------

    .. pluginparameters::

     * - accuracy
       - |float|
       - The accuracy a of Eqs. (2)-(4) and (10), in (0, 1]: a record k
         contributes at p only if its weight w_k(p) >= 1/a, so its sphere of
         influence has radius a R_k. Smaller is more accurate and makes more
         records. (Default: 0.15)

     * - max_depth
       - |int|
       - Longest path depth, as in Mitsuba's ``path`` (-1 is infinite). 1: only
         visible emitters; 2: direct light; 3: direct light plus the first
         indirect diffuse bounce from the records (the paper's setting); larger
         values let the records gather further bounces with ``path``.
         (Default: 3)

     * - hemisphere_samples
       - |int|
       - Rays per record, stratified as M x 2M cells (rounded to that shape).
         The default was chosen on the speed-against-accuracy chart of the
         sun-and-sky Sponza (``docs/charts/sponza_sun_sky_512.png``).
         (Default: 512)

     * - min_radius
       - |float|
       - Smallest splat radius a R_k of a record, in pixels at the record's
         depth in the view that created it (screen-space clamping of R_k,
         Tabellion and Lamorlette 2004): it bounds the record count in
         concave corners, where R_k tends to zero. (Default: 2)

     * - max_radius
       - |float|
       - Largest splat radius a R_k in pixels; it keeps open regions from
         being covered by a few blotchy records. (Default: 64)

     * - gradients
       - |bool|
       - Extrapolate records with their rotational and translational
         gradients (Eq. 8). (Default: |true|)

     * - direct_light
       - |string|
       - How each emitter's light is estimated (:mod:`mi_splat.lights`;
         ``stats['lights']`` says where each went). ``'auto'``: delta
         lights (point, spot, directional) evaluated exactly, one shadow ray
         per light and sample (above 8 of them: sampled); environment
         emitters through the cache (escaping record rays gather them);
         area lights sampled with MIS, stratified across each pixel's
         samples. ``'exact'``: as ``'auto'`` but environments sampled too;
         ``'sample'``: every emitter sampled, as in Mitsuba's ``direct``;
         ``'cache'``: as ``'auto'``, and area lights through the cache too.
         (Default: ``'auto'``)

     * - direct_supersampling
       - |int|
       - Camera rays per pixel sample for the visible emission and the direct
         light (1 to 64): the direct light, where an image's contrast is
         (shadow edges, lights seen directly), anti-aliases on that many
         times more samples than the cached light, which is smooth, needs
         (its samples are attributed to the parent sample's film position).
         (Default: 4)

     * - emitter_samples
       - |int|
       - Light samples per camera ray for the sampled emitters, as in
         Mitsuba's ``direct`` integrator. (Default: 1)

     * - bsdf_samples
       - |int|
       - BSDF samples per pixel sample for the sampled emitters. (Default: 1)

     * - hide_emitters
       - |bool|
       - Hide directly visible emitters. (Default: |false|)

     * - max_records
       - |int|
       - Most records the cache may hold; placement stops there and reports
         the samples left uncovered (their indirect light is zero).
         (Default: 500000)

     * - max_passes
       - |int|
       - Most placement passes per render. (Default: 64)

     * - weighting
       - |string|
       - ``'paper'``: accumulate w_k of Eq. (2), which jumps from 1/a to 0
         at the edge of a record's sphere (the seams of classic irradiance
         caching show as discs in the indirect light); ``'smooth'``:
         accumulate ``w_k - 1/a``, which falls to zero there, so no seam
         shows, for about 4% more relMSE on the Cornell box (fewer records
         share each point). Both use the test of Eq. (3).
         (Default: ``'paper'``)

     * - placement
       - |string|
       - ``'parallel'``: passes of well-separated records computed in batches;
         ``'sequential'``: the paper's pixel-by-pixel scan, one record at a
         time (a reference for small images only). (Default: ``'parallel'``)

     * - radiance_accuracy
       - |float|
       - The accuracy of radiance records (glossy surfaces), in (0, 1]; the
         paper uses 0.25 and 0.2. (Default: 0.2)

     * - hsh_order
       - |int| or |string|
       - HSH order of radiance records and BRDF projections. ``'auto'``:
         per glossy BSDF, the smallest order that keeps 95% of its lobe's
         energy (up to ``max_hsh_order``; sharper lobes are traced); a
         number forces that order on every glossy BSDF. (Default: ``'auto'``)

     * - max_hsh_order
       - |int|
       - Highest order ``'auto'`` may choose (the paper uses up to 10).
         (Default: 10)

     * - trace_samples
       - |int|
       - BSDF samples per pixel sample for glossy lobes too sharp for the
         cache, and for specular (delta) reflection: their indirect light is
         traced rather than interpolated. (Default: 1)

    First-bounce global illumination by irradiance and radiance caching
    without a spatial data structure. Each render follows Algorithm 2 of the paper:

    1. a G-buffer of every image sample by ray casting;
    2. the records already in the cache are splatted (Algorithm 1) onto a
       per-sample splat buffer of weighted irradiance and weights;
    3. placement passes add records where no record meets Eq. (3), compute
       them by stratified hemisphere sampling (irradiance, harmonic-mean
       distance, rotational and translational gradients) and splat them;
    4. the buffer is normalised (Eq. 1), multiplied by the diffuse
       reflectance, and combined with direct light (emitter and BSDF
       sampling with MIS) and visible emission.

    Glossy surfaces (paper, Section 4.2): a BSDF with a glossy lobe gets
    radiance records (incoming radiance in hemispherical harmonics, with
    translational gradients) in a second splat buffer, placed in the same
    passes; Eq. (9) rotates them to each pixel's frame and dots them with
    the BSDF's tabulated HSH projection. A BSDF with both lobes (``phong``,
    ``roughplastic``) gets both kinds of record, each for its part. Lobes
    too sharp for ``max_hsh_order``, anisotropic or textured glossy lobes,
    and specular reflection are traced per pixel instead. A diffuse-only
    scene does no harmonics work (``stats['harmonics']``).

    Records persist across renders of the same scene (``integrator.cache``,
    ``integrator.radiance_cache``); ``integrator.stats`` describes the last
    render. Glossy and specular transmission receive direct light only.

    .. tabs::

        .. code-tab:: python

            'type': 'radiance_cache_splat',
            'accuracy': 0.15,
            'hemisphere_samples': 512
    """

    def __init__(self, props=mi.Properties()):
        super().__init__(props)
        self.accuracy = _number(props, 'accuracy', 0.15, float, lo=0.0, hi=1.0, lo_open=True)
        self.max_depth = _number(props, 'max_depth', 3, int, lo=-1)
        if self.max_depth == 0:
            raise ValueError("radiance_cache_splat: 'max_depth' must be -1 (infinite) or >= 1")
        self.hemisphere_samples = _number(props, 'hemisphere_samples', 512, int, lo=8)
        self.min_radius = _number(props, 'min_radius', 2.0, float, lo=0.0, lo_open=True)
        self.max_radius = _number(props, 'max_radius', 64.0, float, lo=self.min_radius)
        self.gradients = _flag(props, 'gradients', True)
        self.emitter_samples = _number(props, 'emitter_samples', 1, int, lo=0)
        self.bsdf_samples = _number(props, 'bsdf_samples', 1, int, lo=0)
        if self.emitter_samples + self.bsdf_samples == 0:
            raise ValueError("radiance_cache_splat: 'emitter_samples' and 'bsdf_samples' "
                             "cannot both be 0")
        self.direct_light = _choice(props, 'direct_light', 'auto', lights.MODES)
        self.direct_supersampling = _number(props, 'direct_supersampling', 4, int, lo=1, hi=64)
        self.hide_emitters = _flag(props, 'hide_emitters', False)
        self.max_records = _number(props, 'max_records', 500_000, int, lo=1)
        self.max_passes = _number(props, 'max_passes', 64, int, lo=1)
        self.placement = _choice(props, 'placement', 'parallel', ('parallel', 'sequential'))
        self.weighting = _choice(props, 'weighting', 'paper', ('paper', 'smooth'))
        self.radiance_accuracy = _number(props, 'radiance_accuracy', 0.2, float, lo=0.0,
                                         hi=1.0, lo_open=True)
        self.max_hsh_order = _number(props, 'max_hsh_order', 10, int, lo=1, hi=hsh.MAX_ORDER)
        order = props.get('hsh_order', 'auto')
        if order != 'auto':
            order = _number(props, 'hsh_order', 0, int, lo=1, hi=hsh.MAX_ORDER)
        self.hsh_order = order
        self.trace_samples = _number(props, 'trace_samples', 1, int, lo=1)

        self.strat = hemisphere.Stratification.of(self.hemisphere_samples)
        extra = -1 if self.max_depth == -1 else max(0, self.max_depth - 3)
        self._path = None
        if extra != 0:
            self._path = mi.load_dict({'type': 'path',
                                       'max_depth': -1 if extra < 0 else extra + 1})
        self.record_settings = hemisphere.RecordSettings(
            strat=self.strat, accuracy=self.accuracy, min_radius=self.min_radius,
            max_radius=self.max_radius, extra_bounces=1 if extra != 0 else 0)

        self.cache = RecordCache()
        self.radiance_cache = RadianceCache()
        self.materials = None
        self.routing = None
        self._transmissive = False
        self.stats = {}
        self._scene_key, self._scene_shapes = None, []

    PARAMETERS = ('accuracy', 'max_depth', 'hemisphere_samples', 'min_radius', 'max_radius',
                  'gradients', 'direct_light', 'direct_supersampling', 'emitter_samples',
                  'bsdf_samples', 'hide_emitters',
                  'max_records', 'max_passes', 'placement', 'weighting', 'radiance_accuracy',
                  'hsh_order', 'max_hsh_order', 'trace_samples')

    def parameters(self) -> dict:
        """The plugin's parameters, as a dict ``mi.load_dict`` accepts."""
        return {name: getattr(self, name) for name in self.PARAMETERS}

    def to_string(self):
        return (f'RadianceCacheSplatIntegrator[accuracy={self.accuracy}, '
                f'max_depth={self.max_depth}, hemisphere={self.strat.M}x{self.strat.N}, '
                f'records={len(self.cache)}]')

    def aov_names(self):
        return []

    # =========================================================================
    #                           Rendering (Algorithm 2)
    # =========================================================================

    def render(self, scene: mi.Scene, sensor=0, seed=0, spp: int = 0,
               develop: bool = True, evaluate: bool = True) -> mi.TensorXf:
        if not develop:
            raise RuntimeError('radiance_cache_splat: develop=False is not supported')
        sensor = _sensor(scene, sensor)
        with dr.suspend_grad():
            gb, grid, layers = self._render_samples(scene, sensor, seed, spp)
            film = sensor.film()
            L = layers['rgb']
            channels = [L.x, L.y, L.z]
            if mi.has_flag(film.flags(), mi.FilmFlags.Alpha):
                channels.append(dr.select(gb.hit, 1.0, 0.0))
            rays = None
            if layers['direct_rays'] is not None:
                Ld, pos = layers['direct_rays']
                rays = ([Ld.x, Ld.y, Ld.z] + [mi.Float(0.0)] * (len(channels) - 3), pos)
            return to_film(film, develop_image(film, grid, gb.pos, channels, rays))

    LAYERS = ('rgb', 'direct', 'indirect', 'glossy', 'irradiance', 'weight', 'records')

    def render_layers(self, scene: mi.Scene, sensor=0, seed=0, spp: int = 0,
                      names=LAYERS, max_new_records: int | None = None) -> dict:
        """Render and return NumPy (H, W, C) images, each developed with the
        film's reconstruction filter: ``rgb``, ``direct`` (visible emission
        plus direct light), ``indirect`` (the cached bounce: diffuse and
        glossy), ``glossy`` (its glossy part: radiance records and traced
        lobes), ``irradiance`` (normalised irradiance splat buffer),
        ``weight`` (sum of record weights) and ``records`` (record centres
        projected to pixels, counted).  ``names`` selects layers;
        ``max_new_records`` bounds the records this render may add (see
        :meth:`render_frame`)."""
        unknown = set(names) - set(self.LAYERS)
        if unknown:
            raise ValueError(f'radiance_cache_splat: unknown layers {sorted(unknown)}')
        sensor = _sensor(scene, sensor)
        with dr.suspend_grad():
            gb, grid, layers = self._render_samples(scene, sensor, seed, spp, max_new_records)
            film = sensor.film()
            image_names = [n for n in names if n != 'records']
            channels, ray_channels = [], []
            Ld = layers['direct_rays'][0] if layers['direct_rays'] is not None else None
            for name in image_names:
                v = layers[name]
                channels += [v.x, v.y, v.z] if dr.depth_v(v) > 1 else [v]
                if Ld is not None:
                    ray_channels += [Ld.x, Ld.y, Ld.z] if name in ('rgb', 'direct') else \
                        [mi.Float(0.0)] * (3 if dr.depth_v(v) > 1 else 1)
            rays = (ray_channels, layers['direct_rays'][1]) if Ld is not None else None
            raw = np.array(develop_image(film, grid, gb.pos, channels, rays))
        out, c = {}, 0
        for name in image_names:
            width = 1 if name == 'weight' else 3
            out[name] = raw[..., c:c + width]
            c += width
        if 'records' in names:
            out['records'] = self._record_count_image(sensor)
        return out

    def render_frame(self, scene: mi.Scene, sensor=0, seed=0, spp: int = 0,
                     max_new_records: int = 100) -> dict:
        """One progressive frame (paper, Section 6.2): Algorithm 2 with at most
        ``max_new_records`` new records (irradiance and radiance together),
        reusing the cache.  Samples no record covers yet take the
        hole-filling estimate of :meth:`mi_splat.splat.SplatBuffer.filled`
        (the mean of covered samples nearby), so a frame never has holes and
        converges to the full-cache image as records arrive.  Returns the
        ``rgb`` and ``indirect`` layers as NumPy arrays; ``stats['covered']``
        is the fraction of samples records cover."""
        return self.render_layers(scene, sensor, seed, spp, names=('rgb', 'indirect'),
                                  max_new_records=max_new_records)

    def _render_samples(self, scene, sensor, seed, spp, budget=None):
        """Algorithm 2 over every sample of the film; returns the G-buffer, the
        sample grid and per-sample layers (``rgb``, ``direct``, ...).
        ``budget`` bounds the new records (progressive frames)."""
        timer = _StageTimer()
        with timer('tables'):
            self._bind_scene(scene)
        sampler, grid = self._prepare(sensor, seed, spp)
        cached, cached_r = len(self.cache), len(self.radiance_cache)
        glossy = self._radiance_enabled

        with timer('gbuffer'):                                        # Step 1
            gb = gbuffer.build(scene, sensor, sampler, grid,
                               materials=self.materials if glossy else None,
                               strata=self._strata(grid, seed, 1))
        buffer = self._splat_buffer(grid.count)
        r_buffer = self._splat_buffer(grid.count, self.radiance_accuracy)
        work = {'pairs': 0, 'candidates': 0, 'flat': 0, 'tilted': 0}

        def splat_records(records):                                   # Algorithm 1
            with timer('splat'):
                work['pairs'] += splat.splat(records, gb, sensor, grid, buffer)

        def splat_radiance(records):                                  # Eq. (9)
            with timer('radiance_splat'):
                done = radiance_splat.splat_radiance(records, gb, sensor, grid, r_buffer,
                                                     self.materials)
                for key, value in done.items():
                    work[key] += value

        # Seeded by the render's seed and the cache's state: a render is
        # reproducible and its passes are independent
        def compute_records(points, pass_index):
            with timer('records'):
                return self._compute_records(scene, points, (int(seed), cached, pass_index))

        def compute_radiance(points, pass_index):
            with timer('radiance_records'):
                return self._compute_radiance_records(scene, points,
                                                      (int(seed), cached_r, pass_index, 1))

        kinds = []
        if self._indirect_enabled:
            splat_records(self.cache.records)                         # Step 2
            kinds.append(placement.RecordKind(buffer, gb.valid, compute_records, splat_records,
                                              max(0, self.max_records - cached)))
            if glossy:
                splat_radiance(self.radiance_cache.records)
                kinds.append(placement.RecordKind(
                    r_buffer, gb.mat != gbuffer.NONE, compute_radiance, splat_radiance,
                    max(0, self.max_records - cached_r), RadianceRecordSet.concat))
            placed = self._place(gb, grid, kinds, timer, budget)      # Steps 3 and 4
            self.cache.append(placed[0].records)
            if glossy:
                self.radiance_cache.append(placed[1].records)
        else:
            placed = []
        # One result per kind of record (none placed where a kind is absent)
        none = placement.PlacementResult(None, 0, 0, 0)
        placed_i, placed_r = placed + [none] * (2 - len(placed))

        with timer('direct'):
            Ld, direct_rays = self._direct(scene, sensor, grid, seed)
        with timer('traced'):
            Lt, traced_rays = self._traced(scene, sampler, gb)
        with timer('compose'):
            layers = _compose(gb, grid, buffer, r_buffer, Ld, Lt)    # normalise, combine
            layers['direct_rays'] = direct_rays

        direct_rays = direct.direct_rays(self.routing, self.direct_supersampling,
                                         self.emitter_samples, self.bsdf_samples) \
            if self.max_depth != 1 else self.direct_supersampling
        uncovered = placed_i.uncovered + placed_r.uncovered
        served = sum(int(dr.count(k.valid)[0]) for k in kinds)
        self.stats = {
            'records': len(self.cache), 'new_records': len(self.cache) - cached,
            'radiance_records': len(self.radiance_cache),
            'new_radiance_records': len(self.radiance_cache) - cached_r,
            'passes': max(placed_i.passes, placed_r.passes), 'uncovered': uncovered,
            'converged': uncovered == 0,
            'covered': 1.0 - uncovered / served if served else 1.0,
            'rays': grid.count * (1 + direct_rays) + placed_i.rays + placed_r.rays + traced_rays,
            'hemisphere_samples': self.strat.count, 'samples': grid.count,
            'lights': self.routing.summary(),
            'splat_pairs': work['pairs'],
            'harmonics': {
                'materials': self.materials.summary() if self.materials else [],
                'order': self.radiance_cache.order if glossy else 0,
                'coefficients': hsh.count(self.materials.order) if glossy else 0,
                'candidate_pairs': work['candidates'], 'flat_pairs': work['flat'],
                'tilted_pairs': work['tilted']},
            'seconds': timer.seconds(),
        }
        return gb, grid, layers

    def _place(self, gb, grid, kinds, timer, budget=None):
        if self.placement == 'parallel':
            placed = placement.place_parallel(gb, grid, kinds, start_cell=self.max_radius,
                                              max_passes=self.max_passes, timer=timer,
                                              budget=budget)
        else:
            placed = placement.place_sequential(gb, grid, kinds)
        left = sum(p.uncovered for p in placed)
        if left > 0 and budget is None:
            mi.Log(mi.LogLevel.Warn,
                   f'radiance_cache_splat: {left} samples left without a record '
                   f'(max_records={self.max_records}, max_passes={self.max_passes}); '
                   'their indirect light is estimated from covered samples nearby')
        return placed

    def _traced(self, scene, sampler, gb):
        """Glossy and specular reflection of indirect light at samples whose
        lobe is too sharp for the cache (``gb.traced``), by BSDF sampling."""
        if not (self._radiance_enabled and self.materials.traced):
            return mi.Color3f(0.0), 0
        count = int(dr.count(gb.traced)[0])
        if count == 0:
            return mi.Color3f(0.0), 0
        Lt = direct.traced_reflection(
            scene, sampler, gb.o, gb.d, gb.traced, self.trace_samples,
            lambda s, ray, active: hemisphere.incident_radiance(
                scene, self.routing, s, ray, self.record_settings.extra_bounces, self._path,
                active))
        dr.eval(Lt)
        return mi.Color3f(Lt), count * self.trace_samples * 2

    def _direct(self, scene, sensor, grid, seed):
        """Visible emission and direct light (times the sensor's weight), each
        emitter by its route, on ``direct_supersampling`` camera rays per
        sample; sub-pixel positions and light samples stratified across each
        pixel's samples.

        Returns ``(Ld, rays)``.  With a box filter (or one ray per sample)
        a sample's rays lie in its own pixel, and their mean ``Ld`` joins
        the sample; ``rays`` is None.  With other filters each ray is
        developed at its own film position (:mod:`mi_splat.develop`):
        ``Ld`` is zero and ``rays`` is ``(L, positions)``."""
        D = self.direct_supersampling
        routing = self.routing if self.max_depth != 1 else LightRouting.none()
        L, pos = direct.image_direct(scene, sensor, grid, routing, self._strata(grid, seed, D),
                                     D, self.emitter_samples, self.bsdf_samples,
                                     self.hide_emitters, self._transmissive)
        dr.eval(L)
        if D == 1:
            return L, None
        if sensor.film().rfilter().is_box_filter():
            return mi.Color3f([dr.block_sum(c, D) / D for c in L]), None
        return mi.Color3f(0.0), (L, pos)

    @staticmethod
    def _strata(grid, seed, per_sample):
        """Stratified points over each pixel, per render seed, for
        ``per_sample`` estimates per sample of ``grid``."""
        return PixelStrata(dr.arange(mi.UInt32, grid.count * per_sample), grid.spp * per_sample,
                           (int(seed) * 0x2545F491 + 0x3C6EF372) & 0xFFFFFFFF)

    def _splat_buffer(self, count, accuracy=None):
        return splat.SplatBuffer(count, accuracy or self.accuracy,
                                 smooth=self.weighting == 'smooth')

    @property
    def _radiance_enabled(self) -> bool:
        """Whether this scene has glossy lobes the records serve (cached or traced)."""
        return self._indirect_enabled and self.materials is not None \
            and bool(self.materials.materials)

    @property
    def _indirect_enabled(self) -> bool:
        return self.max_depth == -1 or self.max_depth >= 3

    def _compute_records(self, scene, points, key, settings=None):
        seed = hash(key) & 0x7FFFFFFF
        records, rays = hemisphere.compute_records(
            scene, points, settings or self.record_settings, seed=seed,
            path_integrator=self._path, routing=self.routing)
        if not self.gradients:
            records.grad_r = dr.zeros(mi.Matrix3f, len(records))
            records.grad_t = dr.zeros(mi.Matrix3f, len(records))
        return records, rays

    def _compute_radiance_records(self, scene, points, key, settings=None):
        records, rays = hemisphere.compute_radiance_records(
            scene, points, settings or self.record_settings, self.materials.order,
            self.radiance_accuracy,
            seed=hash(key) & 0x7FFFFFFF, path_integrator=self._path, routing=self.routing)
        if not self.gradients:
            records.grad_s = dr.zeros(mi.Float, dr.width(records.grad_s))
            records.grad_t = dr.zeros(mi.Float, dr.width(records.grad_t))
        return records, rays

    def _prepare(self, sensor, seed, spp):
        """A seeded clone of the sensor's sampler and the sample grid."""
        film = sensor.film()
        sampler = sensor.sampler().clone()
        if spp != 0:
            sampler.set_sample_count(spp)
        spp = sampler.sample_count()
        sampler.set_samples_per_wavefront(spp)
        grid = SampleGrid.of(film, spp)
        sampler.seed(dr.opaque(mi.UInt32, int(seed) & 0xFFFFFFFF), grid.count)
        film.prepare([])
        return sampler, grid

    # =========================================================================
    #                               Record cache
    # =========================================================================

    def clear_cache(self):
        """Drop all records (irradiance and radiance)."""
        self.cache.clear()
        self.radiance_cache.clear()

    def use_cache(self, scene: mi.Scene, cache: RecordCache,
                  radiance_cache: RadianceCache | None = None):
        """Render ``scene`` from now on with these records (placement adds
        only what they leave uncovered)."""
        self._bind_scene(scene)
        self.cache = cache
        self.radiance_cache = radiance_cache or RadianceCache()

    def recompute_records(self, scene: mi.Scene, hemisphere_samples: int, seed: int = 0):
        """The current records recomputed with ``hemisphere_samples`` rays
        each, at the same positions, normals and radii (so that they cover
        exactly the same samples): a cache with less noise inside its
        records and the same interpolation, for the error budget.  Returns
        ``(RecordCache, RadianceCache)``."""
        self._bind_scene(scene)
        settings = dataclasses.replace(self.record_settings,
                                       strat=hemisphere.Stratification.of(hemisphere_samples))

        def points(records):
            ones = dr.full(mi.Float, 1.0, len(records))
            return hemisphere.RecordPoints(records.p, records.n, records.n, ones, records.R)

        with dr.suspend_grad():
            cache, radiance = RecordCache(), RadianceCache()
            if len(self.cache):
                cache.append(self._compute_records(scene, points(self.cache.records),
                                                   (-1, int(seed), 0), settings)[0])
            if len(self.radiance_cache):
                radiance.append(self._compute_radiance_records(
                    scene, points(self.radiance_cache.records), (-1, int(seed), 0, 1),
                    settings)[0])
        return cache, radiance

    def _bind_scene(self, scene):
        """Records are reused across renders of the same scene only.

        The scene is recognised by its shapes, which are kept alive here so
        that their identities cannot be reused by another scene (Mitsuba
        scenes take no weak references, and holding the scene itself would
        make a reference cycle through C++).  Edits of a scene through
        ``mi.traverse`` are not detected: call :meth:`clear_cache` after them.
        """
        shapes = list(scene.shapes())
        key = tuple(id(s) for s in shapes)
        if self._scene_key is not None and key != self._scene_key:
            self.clear_cache()
        if key != self._scene_key or self.materials is None:
            # The glossy BSDFs of the scene, their HSH orders and BRDF tables
            self.materials = GlossyMaterials.of(scene, self.hsh_order, self.max_hsh_order)
            # Where each emitter's light goes (exact, sampled, cached)
            self.routing = LightRouting(scene, self.direct_light, self._indirect_enabled)
            self._transmissive = any(
                mi.has_flag(s.bsdf().flags(), mi.BSDFFlags.Transmission)
                for s in shapes if s.bsdf() is not None)
        self._scene_key, self._scene_shapes = key, shapes

    def splat(self, cache: RecordCache, scene: mi.Scene, sensor=0) -> mi.TensorXf:
        """The normalised indirect irradiance (H, W, 3) that ``cache``'s records
        give at one G-buffer point per pixel centre, ``(x + 0.5, y + 0.5) / size``
        (zero where no record contributes)."""
        sensor = _sensor(scene, sensor)
        grid = SampleGrid.centres(sensor.film())
        w, h = grid.width, grid.height
        with dr.suspend_grad():
            gb = gbuffer.build(scene, sensor, None, grid, centered=True)
            buffer = self._splat_buffer(grid.count)
            splat.splat(cache.records, gb, sensor, grid, buffer)
            E = buffer.normalized()
            return mi.TensorXf(dr.ravel(E), shape=(h, w, 3))

    def _record_count_image(self, sensor):
        film = sensor.film()
        w, h = [int(v) for v in film.crop_size()]
        img = np.zeros((h, w, 1), np.float32)
        if len(self.cache) == 0:
            return img
        uv, in_front = splat.project(sensor, self.cache.records.p)
        uv = np.array(uv).T
        ok = np.array(in_front, dtype=bool) & np.all(np.isfinite(uv), axis=1)
        x = np.floor(uv[ok, 0]).astype(np.int64)
        y = np.floor(uv[ok, 1]).astype(np.int64)
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        np.add.at(img[..., 0], (y[inside], x[inside]), 1.0)
        return img


# =============================================================================
#                                   Helpers
# =============================================================================

def _compose(gb, grid, buffer, r_buffer, Ld, Lt) -> dict:
    """Normalise the splat buffers (Eq. 1), turn irradiance into outgoing
    diffuse radiance (Eq. 6: rho / pi E), add the glossy radiance of the
    radiance records (already outgoing, Eq. 9) or of traced reflection, and
    ``Ld``, the visible emission and direct light (already weighted);
    per-sample layers, weighted by the sensor's sampling weight."""
    E = buffer.filled(gb.valid, grid)
    diffuse = dr.select(gb.valid, gb.rho * dr.inv_pi * E, 0.0)
    has_lobe = gb.mat != gbuffer.NONE
    glossy = dr.select(has_lobe, r_buffer.filled(has_lobe, grid), 0.0) + Lt
    indirect = diffuse + glossy
    layers = {'rgb': Ld + indirect * gb.weight, 'direct': Ld,
              'indirect': indirect * gb.weight, 'glossy': glossy * gb.weight,
              'irradiance': E, 'weight': buffer.w}
    dr.eval(*layers.values())
    return layers


class _StageTimer:
    """Wall-clock seconds per stage, synchronising the device at stage ends
    (Dr.Jit launches kernels asynchronously)."""

    STAGES = ('tables', 'gbuffer', 'pick', 'records', 'splat', 'radiance_records',
              'radiance_splat', 'direct', 'traced', 'compose')

    def __init__(self):
        self.t0 = time.perf_counter()
        self.acc = dict.fromkeys(self.STAGES, 0.0)

    @contextmanager
    def __call__(self, name):
        t = time.perf_counter()
        try:
            yield
        finally:
            dr.sync_thread()
            self.acc[name] += time.perf_counter() - t

    def seconds(self):
        dr.sync_thread()
        return {**self.acc, 'total': time.perf_counter() - self.t0}


def _sensor(scene, sensor):
    if isinstance(sensor, int):
        sensors = scene.sensors()
        if not 0 <= sensor < len(sensors):
            raise IndexError(f'radiance_cache_splat: sensor index {sensor} out of range')
        return sensors[sensor]
    return sensor


def _number(props, name, default, kind, lo=None, hi=None, lo_open=False):
    value = props.get(name, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            (kind is int and not float(value).is_integer()):
        raise ValueError(f"radiance_cache_splat: '{name}' must be "
                         f"{'an integer' if kind is int else 'a number'}, got {value!r}")
    value = kind(value)
    if not np.isfinite(value) or (lo is not None and (value < lo or (lo_open and value == lo))) \
            or (hi is not None and value > hi):
        lo_s = '' if lo is None else (f'> {lo}' if lo_open else f'>= {lo}')
        hi_s = '' if hi is None else f'<= {hi}'
        raise ValueError(f"radiance_cache_splat: '{name}' must be "
                         f"{' and '.join(s for s in (lo_s, hi_s) if s)}, got {value!r}")
    return value


def _choice(props, name, default, choices):
    value = props.get(name, default)
    if value not in choices:
        raise ValueError(f"radiance_cache_splat: '{name}' must be one of "
                         f"{', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


def _flag(props, name, default):
    value = props.get(name, default)
    if not isinstance(value, bool):
        raise ValueError(f"radiance_cache_splat: '{name}' must be a boolean, got {value!r}")
    return value
