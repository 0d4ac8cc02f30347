"""The ``radiance_cache_splat`` integrator: Radiance Cache Splatting
(Gautron, Krivanek, Bouatouch, Pattanaik, EGSR 2005) as a Mitsuba 3 plugin.

This is the plugin's Mitsuba face: parameters (:mod:`mi_splat.settings`),
``render`` and the AOVs, the record caches.  The algorithm is
:mod:`mi_splat.pipeline` over the kinds of record of :mod:`mi_splat.kinds`.
"""

from __future__ import annotations

import dataclasses
import gc
from contextlib import ExitStack, contextmanager

import drjit as dr
import mitsuba as mi
import numpy as np

from . import calls, denoiser, develop, gbuffer, jit, sensors, settings as params, splat, threads
from .brdf import GlossyMaterials
from .develop import to_film
from .gbuffer import SampleGrid
from .hemisphere import RecordPoints, RecordSettings, Stratification
from .kinds import IrradianceKind, RadianceKind
from .lights import LightRouting
from .progress import progress
from .pipeline import (RenderStats, SceneContext, StageTimer, join_stats, prepare,
                       render_samples, served_anywhere)
from .records import RadianceCache, RecordCache
from .scene_state import SceneState
from .splat import SplatBuffer, SplatTarget, Weighting

VARIANT = mi.variant()   # the variant this module's class was defined for

_HEAD = r"""
    .. _integrator-radiance_cache_splat:

    Radiance cache splatting (:monosp:`radiance_cache_splat`)
    ---------------------------------------------------------

"""

_BODY = r"""
    First-bounce global illumination by irradiance and radiance caching
    without a spatial data structure. Each render follows Algorithm 2 of the paper:

    1. a G-buffer of every image sample by ray casting;
    2. the records already in the cache are splatted (Algorithm 1) onto a
       per-sample splat buffer of weighted irradiance and weights;
    3. placement passes add records where no record meets Eq. (3), compute
       them by stratified hemisphere sampling (irradiance, rotational and
       translational gradients, and a radius from the irradiance's second
       derivative) and splat them;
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
    render (:class:`mi_splat.pipeline.RenderStats`). Glossy and specular
    transmission receive direct light only. The layers (direct, indirect,
    ...) come out as AOVs after the film's channels with ``aovs``.

    .. tabs::

        .. code-tab:: python

            'type': 'radiance_cache_splat',
            'accuracy': 0.15,
            'hemisphere_samples': 512
    .. tabs::

        .. code-tab:: python

            'type': 'radiance_cache_splat',
            'accuracy': 0.15,
            'aovs': 'direct,indirect'
"""


class RadianceCacheSplatIntegrator(mi.SamplingIntegrator):
    __doc__ = _HEAD + '\n'.join('    ' + line if line else line
                                 for line in params.rst_table().split('\n')) + _BODY

    def __init__(self, props=mi.Properties()):
        super().__init__(props)
        self._load_site = calls.LoadSite.of(calls.caller())
        try:
            self.settings = params.read(props)
        except ValueError as e:
            calls.refuse(str(e), ValueError)
        s = self.settings
        self.strat = Stratification.of(s.hemisphere_samples)
        extra = -1 if s.max_depth == -1 else max(0, s.max_depth - 3)
        self._path = None
        self._whole_path = None      # Mitsuba's path for scenes the cache cannot serve
        if extra != 0:
            self._path = mi.load_dict({'type': 'path',
                                       'max_depth': -1 if extra < 0 else extra + 1})
        self.record_settings = RecordSettings(
            strat=self.strat, min_radius=s.min_radius, max_radius=s.max_radius,
            extra_bounces=1 if extra != 0 else 0,
            grazing_bound=s.grazing_bound, sector_bound=s.sector_bound,
            hessian_scale=s.hessian_scale)
        self.cache = RecordCache()
        self.radiance_cache = RadianceCache()
        self.context = None          # the bound scene's SceneContext (see bound)
        self.stats = {}
        self.reuse = {}              # whether the last bind kept the records, and why
        self._scene_key, self._scene_shapes, self._state = None, [], None
        self._binds = 0              # open blocks of bound()

    # (the parameters read most: the rest are integrator.settings.<name>)
    accuracy = property(lambda self: self.settings.accuracy)
    radiance_accuracy = property(lambda self: self.settings.radiance_accuracy)
    max_depth = property(lambda self: self.settings.max_depth)
    hemisphere_samples = property(lambda self: self.settings.hemisphere_samples)

    def parameters(self) -> dict:
        """The plugin's parameters, as a dict ``mi.load_dict`` accepts."""
        return self.settings.as_dict()

    def to_string(self):
        return (f'RadianceCacheSplatIntegrator[accuracy={self.accuracy}, '
                f'max_depth={self.max_depth}, hemisphere={self.strat.M}x{self.strat.N}, '
                f'records={len(self.cache)}]')

    def aov_names(self):
        if self._load_site.nesting(calls.caller()):
            calls.refuse(calls.NOT_NESTED)      # (an 'aov' or 'moment' is loaded around it)
        return self._channels()

    def _channels(self) -> list:
        """The film's AOV channels: those of the ``aovs`` layers."""
        return [c for name in self.settings.aov_layers for c in develop.channel_names(name)]

    def sample(self, scene, sampler, ray, medium=None, active=True):
        calls.refuse(calls.NOT_NESTED)

    def render_forward(self, scene, params, sensor=0, seed=0, spp=0):
        calls.refuse(calls.NOT_DIFFERENTIABLE)

    def render_backward(self, scene, params, grad_in, sensor=0, seed=0, spp=0):
        calls.refuse(calls.NOT_DIFFERENTIABLE)

    # =========================================================================
    #                           Rendering (Algorithm 2)
    # =========================================================================

    def render(self, scene: mi.Scene, sensor=0, seed=0, spp: int = 0,
               develop: bool = True, evaluate: bool = True) -> mi.TensorXf:
        calls.check_call(self, calls.caller())      # (gradients, nesting: before any work)
        if not develop:
            raise RuntimeError('radiance_cache_splat: develop=False is not supported')
        seed = calls.seed_value(seed)
        sensor = sensors.resolve(scene, sensor)
        film = sensor.film()
        alpha = sensors.film_alpha(film)
        names = ('rgb',) + self.settings.aov_layers
        guides = self._guides(names)
        sensors.check_memory(sensor, spp, self.settings.band_samples, names + guides, alpha)
        with self._rendering(scene) as (ctx, timer, log):
            if names + guides == ('rgb',) and not self._served(ctx):
                return self._render_by_path(ctx, sensor, seed, spp, timer, log)
            film.prepare(self._channels())
            data = self._render_views(ctx, sensor, seed, spp, names + guides, alpha, timer,
                                      log=log)
            timer = StageTimer(True, log)
            data = [self._denoised(data, names, guides, alpha, timer)]
            with timer('develop'):
                # (evaluated: no work is left lazy; the parameter 'develop' hides the module)
                image = to_film(film, data)
            self._finish(timer, log)
            return image

    def render_layers(self, scene: mi.Scene, sensor=0, seed=0, spp: int = 0,
                      names=tuple(develop.LAYERS), max_new_records: int | None = None) -> dict:
        """Render and return NumPy (H, W, C) images of the layers ``names``
        (:data:`mi_splat.develop.LAYERS`), each developed with the film's
        reconstruction filter: ``rgb``, ``direct`` (visible emission plus
        direct light), ``indirect`` (the cached bounce: diffuse and glossy),
        ``glossy`` (its glossy part: radiance records and traced lobes),
        ``irradiance`` (normalised irradiance splat buffer), ``weight`` (sum
        of record weights) and ``records`` (record centres projected to
        pixels, counted).  ``max_new_records`` bounds the records this
        render may add (see :meth:`render_frame`).  ``mi.render`` with the
        ``aovs`` parameter gives the same layers through the film."""
        unknown = set(names) - set(develop.LAYERS)
        if unknown:
            raise ValueError(f'radiance_cache_splat: unknown layers {sorted(unknown)}')
        seed = calls.seed_value(seed)
        sensor = sensors.resolve(scene, sensor)
        names = tuple(names)
        if 'rgb' not in names:
            names = ('rgb',) + names
        guides = self._guides(names)
        sensors.check_memory(sensor, spp, self.settings.band_samples, names + guides, False)
        with self._rendering(scene) as (ctx, timer, log):
            data = self._render_views(ctx, sensor, seed, spp, names + guides, False, timer,
                                      max_new_records, log)
            timer = StageTimer(True, log)
            data = self._denoised(data, names, guides, False, timer)
            with timer('develop'):
                image = np.delete(np.array(data), 3, axis=-1)   # (the film's weight channel)
            self._finish(timer, log)
        return develop.split_layers(image, names)

    def _guides(self, names) -> tuple:
        """The guide layers ``denoise`` adds to the layers ``names`` (those
        not asked for already)."""
        return tuple(g for g in denoiser.GUIDES if g not in names) if self.settings.denoise \
            else ()

    def _denoised(self, data, names, guides, alpha, timer):
        """The (H, W, C + 1) output ``data`` of the layers ``names +
        guides``, its RGB denoised where ``denoise`` is set (timed as the
        stage ``'denoise'``), without the ``guides`` layers."""
        if not self.settings.denoise:
            return data
        with timer('denoise'):
            image = denoiser.denoise_image(np.array(data), develop.offsets(names + guides, alpha))
            keep = image.shape[-1] - sum(develop.width(g) for g in guides)
            return mi.TensorXf(np.ascontiguousarray(image[..., :keep]))

    @contextmanager
    def _rendering(self, scene):
        """The scope of one render: gradients suspended, the kernel log
        (:meth:`_jit_log`), and the scene bound (:meth:`bound`, timed as
        the stage ``'tables'``): ``(ctx, timer, log)``."""
        with dr.suspend_grad(), self._jit_log() as log, ExitStack() as scope:
            timer = StageTimer(self.settings.stage_timing, log)
            with timer('tables'):
                ctx = scope.enter_context(self.bound(scene))
            yield ctx, timer, log

    def _served(self, ctx) -> bool:
        """Whether the cache serves a surface of the bound scene (records
        are made only where ``max_depth`` allows the cached bounce)."""
        return not self._indirect_enabled or ctx.served

    def _render_by_path(self, ctx, sensor, seed, spp, timer, log):
        """Every pixel through Mitsuba's ``path`` (same ``max_depth`` and
        ``hide_emitters``): the scene has no surface the cache serves (every
        BSDF specular, or glossy sharper than the records hold), so each
        pixel's light would be traced anyway, and the splat's stages around
        those paths cost 6x ``path``'s time (docs/measurements.md).
        ``stats['estimator']`` says ``'path'``."""
        if self._whole_path is None:
            self._whole_path = mi.load_dict({'type': 'path', 'max_depth': self.max_depth,
                                             'hide_emitters': self.settings.hide_emitters})
        with timer('develop'):
            image = self._whole_path.render(ctx.scene, sensor, seed, spp)
            dr.eval(image)
        seconds = timer.seconds()
        lights = [{'emitter': e.id(), 'type': e.class_name(), 'route': 'path',
                   'reason': 'no surface of the scene gets records'}
                  for e in ctx.scene.emitters()]
        film = sensor.film()
        count = int(dr.prod(film.crop_size())) * (spp or sensor.sampler().sample_count())
        self.stats = {   # (RenderStats' keys, every count of the splat's work zero)
            **dict.fromkeys(RenderStats.__annotations__, 0),
            'estimator': 'path', 'records': len(self.cache),
            'radiance_records': len(self.radiance_cache), 'converged': True, 'covered': 1.0,
            'hemisphere_samples': self.strat.count, 'samples': count, 'lights': lights,
            'harmonics': {}, 'seconds': {**seconds, 'other': 0.0}, 'bands': 1, 'clamped': {},
            'reuse': dict(self.reuse), 'jit': log.summary()}
        return image

    @contextmanager
    def _jit_log(self):
        """The kernel log of one render (``stats['jit']``), and its frame
        (:class:`mi_splat.jit.Frame`).  Python's cyclic garbage collector
        is paused meanwhile: it could free another scene's plugins while a
        kernel is being traced, and a call traced before with one instance
        of a kind of plugin and one traced after with several would put
        the same function into one kernel twice, as a direct and an
        indirect callable of one name, which LLVM rejects ("invalid
        redefinition of function"; docs/engineering-notes.md).

        An interrupted render (Ctrl-C) says so and raises
        ``KeyboardInterrupt`` (``mi.render``'s differentiable wrapper turns
        it into a ``RuntimeError``; ``integrator.render`` does not); the
        integrator stays usable, and its caches keep the records already
        made."""
        collecting = gc.isenabled()
        gc.disable()
        try:
            with threads.rendering(), jit.Frame():
                log = jit.KernelLog().open()
                try:
                    yield log
                finally:
                    log.close()
        except KeyboardInterrupt:
            dr.sync_thread()        # (no kernel left running on the render's arrays)
            mi.Log(mi.LogLevel.Warn, 'radiance_cache_splat: render interrupted; the '
                   'integrator and its caches stay usable')
            raise KeyboardInterrupt('radiance_cache_splat: render interrupted') from None
        finally:
            if collecting:
                gc.enable()

    def _finish(self, timer, log):
        """Add the development's seconds and the kernel log to the stats."""
        seconds = dict(self.stats['seconds'])
        for stage in ('denoise', 'develop'):
            seconds[stage] = timer.acc[stage]
            seconds['total'] += seconds[stage]
        seconds['other'] = max(0.0, seconds['total'] - sum(
            v for k, v in seconds.items() if k not in ('total', 'other')))
        self.stats['seconds'] = seconds
        self.stats['reuse'] = dict(self.reuse)
        self.stats['jit'] = log.summary()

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

    def _render_views(self, ctx, sensor, seed, spp, names, alpha, timer, budget=None,
                      log=None):
        """:meth:`_render_image` of the sensor, or, for a batch sensor, of
        each of its views (side by side in its film, sharing the caches:
        placement in each view costs what a single view's does): the
        (H, W, C + 1) output (:meth:`mi_splat.develop.Output.tensor`).
        ``timer`` times the first view (it holds the binding's seconds)."""
        views = sensors.views(sensor)
        if len(views) == 1:
            return self._render_image(ctx, sensor, seed, spp, names, alpha, timer, budget, log)
        parts, stats = [], []
        for i, view in enumerate(views):
            view_seed = (seed + 7919 * i) & 0xFFFFFFFF
            parts.append(np.array(self._render_image(ctx, view, view_seed, spp, names, alpha,
                                                     timer, budget, log)))
            timer = StageTimer(self.settings.stage_timing, log)
            stats.append(self.stats)
        self.stats = {**join_stats(stats), 'views': len(views)}
        return mi.TensorXf(np.concatenate(parts, axis=1))

    def _render_image(self, ctx, sensor, seed, spp, names, alpha, timer, budget=None,
                      log=None):
        """Algorithm 2 (:func:`mi_splat.pipeline.render_samples`) over the
        film, band by band where it has more than ``band_samples`` samples
        (the bands share the caches: a band's records serve the next), each
        band developed into the layers ``names`` as soon as it is done; the
        (H, W, C + 1) output, evaluated.  ``timer`` times the first band."""
        stats = []
        output = develop.Output(sensor.film(), names, alpha, sensors.sky_alpha(ctx.scene,
                                self.settings.hide_emitters))
        parts = prepare(sensor, seed, spp, self.settings.band_samples)
        settings, record_settings = self._for_film(sensor.film(), parts[0][1].spp, ctx)
        for sampler, grid in progress(parts, 'bands', enabled=len(parts) > 1):
            left = None if budget is None else max(0, budget - sum(
                st['new_records'] + st['new_radiance_records'] for st in stats))
            stats.append(render_samples(ctx, self._kinds(ctx, record_settings), settings,
                                        sensor, sampler, grid, seed, timer, output, left))
            timer = StageTimer(self.settings.stage_timing, log)
        self.stats = join_stats(stats)
        if 'records' in names:
            output.put_records(self._record_count_image(sensor))
        return output.tensor()

    def _irradiance_weighting(self) -> Weighting:
        s = self.settings
        return Weighting(s.accuracy, s.weighting == 'smooth',
                         s.normal_weight if s.gradients else 1.0)

    def _for_film(self, film, spp: int, ctx: SceneContext) -> tuple:
        """The settings and record settings of one render onto ``film`` at
        ``spp``, every film-dependent value resolved once: ``min_radius``
        in pixels for the film's size (at most ``max_radius``),
        ``direct_filter``'s radius for its size, and ``direct_supersampling``
        for its size, the spp and whether an emitter is sampled."""
        s = self.settings
        sampled = self.max_depth != 1 and bool(ctx.routing.sampled)
        D = params.direct_rays_per_sample(s.direct_supersampling, spp, sampled,
                                          tuple(int(v) for v in film.crop_size()))
        pixels = min(params.min_radius_pixels(s.min_radius, film.size()), s.max_radius)
        radius = params.direct_filter_pixels(s.direct_filter, film.size())
        return (dataclasses.replace(s, min_radius=pixels, direct_supersampling=D,
                                    direct_filter=radius),
                dataclasses.replace(self.record_settings, min_radius=pixels))

    def _kinds(self, ctx: SceneContext, record_settings: RecordSettings | None = None) -> list:
        """The kinds of record this scene needs: none where ``max_depth`` < 3,
        irradiance records, and radiance records where a BSDF has a cached
        glossy lobe; their records computed with ``record_settings`` (the
        plugin's, by default)."""
        s = self.settings
        rs = record_settings or self.record_settings
        if not self._indirect_enabled:
            return []
        kinds = [IrradianceKind(self.cache, self._irradiance_weighting(),
                                rs, ctx.routing, s.gradients, self._path)]
        if ctx.materials.cached:
            kinds.append(RadianceKind(
                self.radiance_cache, Weighting(s.radiance_accuracy, s.weighting == 'smooth'),
                rs, ctx.routing, s.gradients, self._path, ctx.materials))
        return kinds

    @property
    def _indirect_enabled(self) -> bool:
        return self.max_depth == -1 or self.max_depth >= 3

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
        with self.bound(scene):
            pass
        self.cache = cache
        self.radiance_cache = radiance_cache or RadianceCache()

    def recompute_records(self, scene: mi.Scene, hemisphere_samples: int, seed: int = 0):
        """The current records recomputed with ``hemisphere_samples`` rays
        each, at the same positions, normals, radii and directional reaches
        (so that they cover exactly the same samples): a cache with less
        noise inside its records and the same interpolation, for the error
        budget.  Returns
        ``(RecordCache, RadianceCache)``."""
        rich = dataclasses.replace(self.record_settings,
                                   strat=Stratification.of(hemisphere_samples))
        out = {'irradiance': RecordCache(), 'radiance': RadianceCache()}
        with self.bound(scene) as ctx, dr.suspend_grad():
            for kind in self._kinds(ctx):
                records = kind.cache.records
                if records is None:
                    continue
                ones = dr.full(mi.Float, 1.0, len(records))
                points = RecordPoints(records.p, records.n, records.n, ones, records.R)
                key = (-1, int(seed), 0) + kind.seed_tag
                new, _ = kind.compute(scene, points, hash(key) & 0x7FFFFFFF, rich)
                if getattr(records, 'near', None) is not None:
                    new.near = records.near      # (sector_bound's reaches, as the radii)
                out[kind.name].append(new, kind.accuracy)
        return out['irradiance'], out['radiance']

    @contextmanager
    def bound(self, scene):
        """``with integrator.bound(scene) as ctx:`` the
        :class:`mi_splat.pipeline.SceneContext` of ``scene`` (its glossy
        materials and light routing) while the block runs, the records made
        anew first if the scene is another one or was edited since the last
        render (:meth:`_bind`); the context lets go of the scene when the
        outermost block ends (see :meth:`_release`)."""
        ctx = self._bind(scene)
        self._binds += 1
        try:
            yield ctx
        finally:
            self._binds -= 1
            if self._binds == 0:
                self._release()

    def _bind(self, scene) -> SceneContext:
        """The :class:`mi_splat.pipeline.SceneContext` of ``scene``: its
        glossy materials and light routing.  Records are reused across
        renders of the same scene while what they depend on stays as it
        was (:mod:`mi_splat.scene_state`): another scene, or an edit
        through ``mi.traverse`` of anything but the sensor, makes them
        anew (and the tables that edit touches); ``self.reuse`` says which
        and why (``stats['reuse']``).  Inside a block of :meth:`bound` the
        scene is bound already and nothing is compared again.

        The scene is recognised by its shapes, which are kept alive here so
        that their identities cannot be reused by another scene (Mitsuba
        scenes take no weak references, and holding the scene itself would
        make a reference cycle through C++).  The context holds the scene
        itself only until :meth:`_release`."""
        shapes = list(scene.shapes())
        key = tuple(id(s) for s in shapes)
        if self._binds and key == self._scene_key:
            self.context.scene = scene
            return self.context
        remake, keep_materials = True, False      # (the context; its BSDF tables)
        if self._state is None:
            given = len(self.cache) + len(self.radiance_cache) > 0
            self._state = SceneState(scene)
            self.reuse = {'kept': given, 'edited': [], 'reason': (
                'records given before the first render (use_cache)' if given
                else 'the first render of this scene')}
        elif key != self._scene_key:
            self._state = SceneState(scene)
            self.reuse = {'kept': False, 'edited': [], 'reason': (
                'another scene than the last render\'s: records belong to one scene')}
        else:
            edits = self._state.edits()
            edited = [k for k, _ in edits.keys]
            if edits.keep_records:
                self.reuse = {'kept': True, 'edited': edited, 'reason': (
                    f'only the sensor was edited ({edits.describe()}): records are in world '
                    'space' if edited else 'no parameter of the scene was edited')}
                remake = False
            else:
                self.reuse = {'kept': False, 'edited': edited,
                              'reason': f'edited: {edits.describe()}'}
                # (BSDF tables no edit touched are kept)
                keep_materials = not {role for _, role in edits.keys} & {'bsdf', 'scene'}
        if not self.reuse['kept']:
            self.clear_cache()
        if self.context is None or remake:
            self.context = self._context(scene, shapes, self.context.materials
                                         if keep_materials else None)
        self.context.scene = scene
        self._scene_key, self._scene_shapes = key, shapes
        return self.context

    def _context(self, scene, shapes, materials=None) -> SceneContext:
        """A new :class:`mi_splat.pipeline.SceneContext` of ``scene``
        (keeping ``materials`` where given)."""
        sensors.check_media(scene, shapes)
        s = self.settings
        ctx = SceneContext(
            scene=scene,
            # The glossy BSDFs of the scene, their HSH orders and BRDF tables
            materials=materials or GlossyMaterials.of(scene, s.hsh_order, s.max_hsh_order),
            # Where each emitter's light goes (exact, sampled, cached)
            routing=LightRouting(scene, s.direct_light, self._indirect_enabled,
                                 s.hemisphere_samples),
            record_settings=self.record_settings, path=self._path)
        ctx.served = served_anywhere(shapes, ctx.materials)
        return ctx

    def _release(self):
        """Drop the bound context's reference to its scene.  A scene owns its
        integrator, so an integrator that kept its scene would make a
        reference cycle through C++ that Python's collector cannot see: the
        whole scene (meshes, textures, Dr.Jit arrays) would never be freed."""
        if self.context is not None:
            self.context.scene = None

    @property
    def materials(self):
        """The bound scene's glossy materials (:class:`mi_splat.brdf.GlossyMaterials`)."""
        return self.context.materials if self.context else None

    @property
    def routing(self):
        """The bound scene's light routing (:class:`mi_splat.lights.LightRouting`)."""
        return self.context.routing if self.context else None

    def splat(self, cache: RecordCache, scene: mi.Scene, sensor=0) -> mi.TensorXf:
        """The normalised indirect irradiance (H, W, 3) that ``cache``'s records
        give at one G-buffer point per pixel centre, ``(x + 0.5, y + 0.5) / size``
        (zero where no record contributes)."""
        sensor = sensors.resolve(scene, sensor)
        grid = SampleGrid.centres(sensor.film())
        w, h = grid.width, grid.height
        with dr.suspend_grad():
            gb = gbuffer.build(scene, sensor, None, grid, centered=True)
            buffer = SplatBuffer(grid.count)
            splat.splat(cache.records, SplatTarget.of(gb, sensor, grid), buffer,
                        self._irradiance_weighting())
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

