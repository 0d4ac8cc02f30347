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
    stages = ('', '')
    seed_tag = ()      # tells the seeds of this kind's records from the others'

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

    def serves(self, gb: GBuffer) -> mi.Bool:
        """The samples this kind's records must cover."""
        raise NotImplementedError

    def compute(self, scene: mi.Scene, points: RecordPoints, seed: int,
                settings: RecordSettings | None = None, lookup=None):
        """``(records, rays)``: one record per entry of ``points``;
        ``lookup`` (records, grid, weighting) lets the cache serve the light
        of the records' hits beyond one bounce (``multibounce='cache'``)."""
        raise NotImplementedError

    def splat(self, records, target: SplatTarget, buffer: SplatBuffer) -> dict:
        """Accumulate ``records`` into ``buffer``; returns work counters."""
        raise NotImplementedError

    def outgoing(self, buffer: SplatBuffer, gb: GBuffer, grid) -> tuple:
        """``(radiance, normalised buffer)`` at every sample: the outgoing
        radiance this kind's records give (hole-filled where uncovered)."""
        raise NotImplementedError

    def filled(self, buffer, valid, grid):
        return buffer.filled(self.weighting.covered(buffer, valid), valid, grid)


class IrradianceKind(RecordKind):
    name = 'irradiance'
    stages = ('records', 'splat')

    def serves(self, gb):
        return gb.valid

    def compute(self, scene, points, seed, settings=None, lookup=None):
        records, rays = irradiance_records.compute_records(
            scene, points, settings or self.settings, self.accuracy, seed=seed,
            path_integrator=self.path, routing=self.routing, lookup=lookup)
        if not self.gradients:
            records.grad_r = dr.zeros(mi.Matrix3f, len(records))
            records.grad_t = dr.zeros(mi.Matrix3f, len(records))
        return records, rays

    def splat(self, records, target, buffer):                         # Algorithm 1
        return {'pairs': splat.splat(records, target, buffer, self.weighting)}

    def outgoing(self, buffer, gb, grid):
        E = self.filled(buffer, gb.valid, grid)
        return dr.select(gb.valid, gb.rho * dr.inv_pi * E, 0.0), E    # Eq. (6)


class RadianceKind(RecordKind):
    name = 'radiance'
    stages = ('radiance_records', 'radiance_splat')
    seed_tag = (1,)

    def __init__(self, cache, weighting, settings, routing, gradients, path_integrator,
                 materials: GlossyMaterials):
        super().__init__(cache, weighting, settings, routing, gradients, path_integrator)
        self.materials = materials

    def serves(self, gb):
        return gb.mat != NONE

    def compute(self, scene, points, seed, settings=None, lookup=None):
        records, rays = radiance_records.compute_radiance_records(
            scene, points, settings or self.settings, self.materials.order, self.accuracy,
            seed=seed, path_integrator=self.path, routing=self.routing, lookup=lookup)
        if not self.gradients:
            records.grad_s = dr.zeros(mi.Float, dr.width(records.grad_s))
            records.grad_t = dr.zeros(mi.Float, dr.width(records.grad_t))
        return records, rays

    def splat(self, records, target, buffer):                         # Eq. (9)
        return radiance_splat.splat_radiance(records, target, buffer, self.weighting,
                                             self.materials)

    def outgoing(self, buffer, gb, grid):
        lobe = self.serves(gb)
        L = dr.select(lobe, self.filled(buffer, lobe, grid), 0.0)
        return L, L
