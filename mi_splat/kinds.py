"""Kinds of record: what the pipeline needs to know of each.

A kind owns its cache and its weighting (accuracy), says which samples it
serves, computes its records at given points and splats them, and turns its
normalised splat buffer into outgoing radiance at the samples:

* :class:`IrradianceKind` -- irradiance records (paper, Section 3) at every
  sample with a diffuse part; outgoing ``rho / pi E`` (Eq. 6);
* :class:`RadianceKind` -- radiance records in hemispherical harmonics
  (Section 4.2) at samples with a cached glossy lobe; outgoing glossy
  radiance by Eq. (9).

:mod:`mi_splat.pipeline` runs Algorithm 2 over a list of kinds and knows no
more of them than this interface.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import irradiance_records, radiance_records, radiance_splat, splat
from .brdf import NONE, GlossyMaterials
from .direct import hit_rays
from .gbuffer import GBuffer
from .hemisphere import RecordPoints, RecordSettings
from .lights import LightRouting
from .records import RecordCache
from .splat import SplatBuffer, SplatTarget, Weighting


class RecordKind:
    """The interface of a kind of record (see the module docstring).

    ``name`` keys its stats; ``stages`` names its two timed stages
    (computing records, splatting them).  ``settings`` says how records
    are computed (rays, radius bounds), ``routing`` which emitters they
    gather; without ``gradients`` their gradients are zero."""

    name = ''
    stages = ('', '')       # the stage names of computing and of splatting its records
    seed_tag = ()           # tells the seeds of this kind's records from the others'
    layer = ''              # the cached light it gives: 'diffuse' or 'glossy'
    counts = ('', '')       # its stats: records in the cache, records new in the render
    gathered = False        # whether traced chains gather its records (max_depth > 3)

    def __init__(self, cache: RecordCache, weighting: Weighting, settings: RecordSettings,
                 routing: LightRouting, gradients: bool, path_integrator=None):
        self.cache, self.weighting, self.settings = cache, weighting, settings
        self.routing, self.gradients, self.path = routing, gradients, path_integrator
        if cache.accuracy is not None and len(cache) and cache.accuracy != weighting.accuracy:
            mi.Log(mi.LogLevel.Warn,
                   f'radiance_cache_splat: {self.name} records made for accuracy '
                   f'{cache.accuracy} are splatted at accuracy {weighting.accuracy}')

    @property
    def accuracy(self) -> float:
        return self.weighting.accuracy

    def harmonics(self, work) -> dict:
        """Its part of ``stats['harmonics']`` from its splat's ``work``
        (:class:`mi_splat.splat.SplatWork`): none but radiance records'."""
        return {}

    def serves(self, gb: GBuffer) -> mi.Bool:
        """The samples this kind's records must cover."""
        raise NotImplementedError

    # shadow rays a record ray's hit casts (set by compute)
    hit_rays = 0

    def compute(self, scene: mi.Scene, points: RecordPoints, seed: int,
                settings: RecordSettings | None = None, counters=None):
        """``(records, rays)``: one record per entry of ``points``.
        With ``counters`` (:class:`mi_splat.jit.Counters`) the records may
        be left unevaluated, and ``rays`` counts the hemisphere rays only:
        the hits are counted in ``counters`` (``<name>_hits``, each casting
        :attr:`hit_rays` more), and the radii the screen-space bounds
        clamped (``<name>_clamped_min``, ``<name>_clamped_max``)."""
        raise NotImplementedError

    def prepare(self, records, target: SplatTarget, counters):
        """``records`` ready to splat onto ``target`` (evaluated)."""
        return records

    def apply(self, prepared, target: SplatTarget, buffer: SplatBuffer, counters) -> dict:
        """Accumulate prepared records into ``buffer``; returns its
        :class:`mi_splat.splat.SplatWork`."""
        raise NotImplementedError

    def splat(self, records, target: SplatTarget, buffer: SplatBuffer, counters) -> dict:
        """Accumulate ``records`` into ``buffer``; returns its
        :class:`mi_splat.splat.SplatWork`."""
        return self.apply(self.prepare(records, target, counters), target, buffer, counters)

    def outgoing(self, buffer: SplatBuffer, gb: GBuffer, grid, holes: bool = True) -> tuple:
        """``(radiance, normalised buffer)`` at every sample: the outgoing
        radiance this kind's records give (hole-filled where uncovered,
        where ``holes`` says there may be such samples)."""
        raise NotImplementedError

    def layers(self, buffer: SplatBuffer, normalised) -> dict:
        """The AOV layers of its splat buffer (``develop.LAYERS``): none."""
        return {}

    def filled(self, buffer, valid, grid, holes=True):
        return buffer.filled(self.weighting.covered(buffer, valid), valid, grid, holes)


class IrradianceKind(RecordKind):
    name = 'irradiance'
    stages = ('records', 'splat')
    layer = 'diffuse'
    counts = ('records', 'new_records')
    gathered = True

    def serves(self, gb):
        return gb.valid

    def compute(self, scene, points, seed, settings=None, counters=None):
        settings = settings or self.settings
        self.hit_rays = hit_rays(self.routing) + settings.extra_bounces
        records, rays = irradiance_records.compute_records(
            scene, points, settings, self.accuracy, seed=seed,
            path_integrator=self.path, routing=self.routing,
            counters=counters, tag=self.name)
        if not self.gradients:
            records.grad_r = dr.zeros(mi.Matrix3f, len(records))
            records.grad_t = dr.zeros(mi.Matrix3f, len(records))
        return records, rays

    def prepare(self, records, target, counters):
        return splat.prepare(records, target, self.weighting, counters)

    def apply(self, boxes, target, buffer, counters):                 # Algorithm 1
        if boxes is not None:
            splat.apply(boxes, target, buffer, self.weighting)
        return splat.SplatWork()

    def outgoing(self, buffer, gb, grid, holes=True):
        E = self.filled(buffer, gb.valid, grid, holes)
        return dr.select(gb.valid, gb.rho * dr.inv_pi * E, 0.0), E    # Eq. (6)

    def layers(self, buffer, normalised):
        return {'irradiance': mi.Color3f(normalised), 'weight': mi.Float(buffer.w)}


class RadianceKind(RecordKind):
    name = 'radiance'
    stages = ('radiance_records', 'radiance_splat')
    seed_tag = (1,)
    layer = 'glossy'
    counts = ('radiance_records', 'new_radiance_records')

    def __init__(self, cache, weighting, settings, routing, gradients, path_integrator,
                 materials: GlossyMaterials):
        super().__init__(cache, weighting, settings, routing, gradients, path_integrator)
        self.materials = materials

    def serves(self, gb):
        return gb.mat != NONE

    def compute(self, scene, points, seed, settings=None, counters=None):
        settings = settings or self.settings
        self.hit_rays = hit_rays(self.routing) + settings.extra_bounces
        records, rays = radiance_records.compute_radiance_records(
            scene, points, settings, self.materials.order, self.accuracy,
            seed=seed, path_integrator=self.path, routing=self.routing,
            counters=counters, tag=self.name)
        if not self.gradients:
            records.grad_s = dr.zeros(mi.Float, dr.width(records.grad_s))
            records.grad_t = dr.zeros(mi.Float, dr.width(records.grad_t))
        return records, rays

    def apply(self, records, target, buffer, counters):               # Eq. (9)
        return radiance_splat.splat_radiance(records, target, buffer, self.weighting,
                                             self.materials)

    def outgoing(self, buffer, gb, grid, holes=True):
        lobe = self.serves(gb)
        L = dr.select(lobe, self.filled(buffer, lobe, grid, holes), 0.0)
        return L, L

    def harmonics(self, work) -> dict:
        return {'order': self.cache.order, 'candidate_pairs': work.candidates,
                'flat_pairs': work.flat, 'tilted_pairs': work.tilted}
