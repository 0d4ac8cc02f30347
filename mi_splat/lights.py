"""Light routing: every emitter through its cheapest correct estimator.

Each emitter of a scene takes one of three routes (``direct_light='auto'``):

``exact``
    Delta lights (``point``, ``spot``, ``directional``: any emitter with a
    delta position or direction, which a BSDF sample can never hit).  Every
    image sample evaluates each of them once, with one shadow ray: no
    light-selection noise, the analogue of the paper's shadow-mapped point
    lights.  Above :data:`MAX_EXACT` delta lights the cost of one ray per
    light per sample outgrows its use, and all delta lights are *sampled*
    instead.
``cached``
    Environment emitters (``constant``, ``envmap``, ``sunsky``: infinite and
    not delta).  A record's hemisphere ray that escapes brings the
    environment's radiance (irradiance and radiance records alike), so the
    environment's light at a surface the cache serves is interpolated from
    the records, as Radiance does for a glow sky and the paper for its
    environment-lit Castle; the direct-light stage skips these emitters for
    reflection (it still samples them for transmission lobes, which no
    record serves).  Only where the cache is used (``max_depth`` of 3 or
    more); otherwise they are sampled.
``sampled``
    Everything else (area lights): per image sample, ``emitter_samples``
    light samples and ``bsdf_samples`` BSDF samples with the power
    heuristic, as Mitsuba's ``direct`` does, but stratified across the
    samples of a pixel (:class:`mi_splat.strata.PixelStrata`).

The explicit modes are for experiments: ``'exact'`` (delta lights exact,
everything else sampled: no light in the cache), ``'sample'`` (every emitter
sampled, as Mitsuba's ``direct``) and ``'cache'`` (as ``'auto'``, and area
lights through the cache too: their emission seen by a record's hemisphere
rays, for large, dim lights whose shadows are soft).

No light is counted twice or dropped: the emission a record's rays see is
exactly the emission the direct-light stage leaves out at the surfaces those
records serve (:meth:`LightRouting.cached_emission`).  Hits of
BSDF-sampled rays (direct light, traced lobes) count an emitter only in the
estimator it is routed to (:meth:`EmitterSet.contains`).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

MODES = ('auto', 'exact', 'sample', 'cache')
MAX_EXACT = 8      # most delta lights evaluated one by one per sample
DELTA = mi.EmitterFlags.DeltaPosition | mi.EmitterFlags.DeltaDirection


def is_delta(emitter) -> bool:
    return mi.has_flag(emitter.flags(), DELTA)


def is_environment(emitter) -> bool:
    return mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite) and not is_delta(emitter)


class EmitterSet:
    """A subset of a scene's emitters, sampled with probabilities
    proportional to their ``sampling_weight`` (as Mitsuba's scene does).

    ``environment`` and ``surface`` say which emitters a ray can hit belong
    to the set: the environment (seen by escaping rays) and emitters on
    shapes.  Delta members are never hit."""

    def __init__(self, scene: mi.Scene, members: list, environment: bool, surface: bool):
        self.members = list(members)
        self.environment, self.surface = environment, surface
        if not self.members:
            return
        index = {id(e): i for i, e in enumerate(scene.emitters())}
        self.ptrs = dr.gather(mi.EmitterPtr, scene.emitters_dr(),
                              mi.UInt32([index[id(e)] for e in self.members]))
        weights = [float(e.sampling_weight()) for e in self.members]
        self.total_weight = sum(weights)
        self.distr = mi.DiscreteDistribution(mi.Float(weights))

    def __len__(self) -> int:
        return len(self.members)

    def __bool__(self) -> bool:
        return bool(self.members)

    @property
    def hittable(self) -> bool:
        """Whether a ray can hit a member (it has a non-delta member)."""
        return any(not is_delta(e) for e in self.members)

    def contains(self, emitter: mi.EmitterPtr) -> mi.Bool:
        """Per lane: whether the (hit) ``emitter`` belongs to the set."""
        if not self.hittable:
            return mi.Bool(False)
        env = emitter.is_environment()
        return (emitter != None) & ((env & self.environment) | (~env & self.surface))  # noqa: E711

    def sample(self, scene: mi.Scene, si, u: mi.Point2f, active):
        """One emitter sample: an emitter chosen by its weight (``u.x``,
        reused), a direction on it, and its visibility by a shadow ray.
        Returns the direction sample (``pdf`` including the selection) and
        the emitted radiance over that pdf, zero where occluded."""
        index, ux, pmf = self.distr.sample_reuse_pmf(u.x, active)
        emitter = dr.gather(mi.EmitterPtr, self.ptrs, index, active)
        ds, weight = emitter.sample_direction(si, mi.Point2f(ux, u.y), active)
        ok = active & (ds.pdf != 0)
        infinite = mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite)
        ok &= ~scene.ray_test(shadow_ray(si, ds, infinite), ok)
        ds.pdf *= pmf
        return ds, dr.select(ok, weight / pmf, 0.0)

    def pdf(self, si, ds: mi.DirectionSample3f, active) -> mi.Float:
        """Solid-angle density with which :meth:`sample` picks ``ds`` (a
        member's direction sample; zero where ``active`` is false)."""
        emitter = ds.emitter
        pmf = emitter.sampling_weight() / self.total_weight
        return dr.select(active, pmf * emitter.pdf_direction(si, ds, active), 0.0)


def shadow_ray(si, ds: mi.DirectionSample3f, infinite) -> mi.Ray3f:
    """The shadow ray of an emitter sample: to the sampled point, or, for
    infinite emitters (environment, directional), along the direction without
    end.  (Their sampled point lies on the scene's bounding sphere, and
    Mitsuba 3.9.1's ``load_dict`` leaves the bounding box of shapes it merges
    invalid: a shadow ray to that point then stops short of occluders.)"""
    ray = si.spawn_ray_to(ds.p)
    if isinstance(infinite, bool):
        return si.spawn_ray(ds.d) if infinite else ray
    ray.d = dr.select(infinite, ds.d, ray.d)
    ray.maxt = dr.select(infinite, dr.largest(mi.Float), ray.maxt)
    return ray


@dataclass
class Route:
    """Where one emitter's light goes, for ``stats['lights']``."""
    emitter: str
    kind: str
    route: str          # 'exact', 'sampled' or 'cached'
    reason: str

    def as_dict(self) -> dict:
        return {'emitter': self.emitter, 'type': self.kind, 'route': self.route,
                'reason': self.reason}


class LightRouting:
    """The routes of a scene's emitters (see the module docstring).

    ``exact``: delta lights evaluated one by one; ``sampled``: the set the
    direct-light stage samples for every lobe; ``cached``: the set whose
    emission the records gather (the direct-light stage samples it for
    transmission lobes only); ``at_hits``: the set a record's hemisphere hit
    samples for its next-event estimate (everything not exact: at the last
    vertex of a path nothing is cached)."""

    def __init__(self, scene: mi.Scene, mode: str = 'auto', cache_enabled: bool = True):
        if mode not in MODES:
            raise ValueError(f"radiance_cache_splat: 'direct_light' must be one of "
                             f"{', '.join(repr(m) for m in MODES)}, got {mode!r}")
        emitters = list(scene.emitters())
        deltas = [e for e in emitters if is_delta(e)]
        exact_ok = mode != 'sample' and len(deltas) <= MAX_EXACT
        cache_env = mode in ('auto', 'cache') and cache_enabled
        cache_area = mode == 'cache' and cache_enabled
        routes, exact, sampled, cached = [], [], [], []
        for i, e in enumerate(emitters):
            kind = e.class_name()
            name = e.id() or f'emitter_{i}'
            if is_delta(e):
                if exact_ok:
                    exact.append(e)
                    routes.append(Route(name, kind, 'exact', 'delta light: one shadow ray '
                                                             'per sample'))
                else:
                    sampled.append(e)
                    why = (f'{len(deltas)} delta lights > {MAX_EXACT}: sampled'
                           if mode != 'sample' else "direct_light='sample'")
                    routes.append(Route(name, kind, 'sampled', why))
            elif is_environment(e) and cache_env:
                cached.append(e)
                routes.append(Route(name, kind, 'cached', 'environment: escaping record '
                                                          'rays gather it'))
            elif cache_area and not is_environment(e):
                cached.append(e)
                routes.append(Route(name, kind, 'cached', "direct_light='cache': record rays "
                                                          'that hit it gather it'))
            else:
                if mode == 'sample':
                    why = "direct_light='sample'"
                elif is_environment(e):
                    why = ('environment, sampled: no cache at this max_depth' if
                           not cache_enabled else f"direct_light='{mode}'")
                else:
                    why = 'area light: stratified emitter and BSDF samples (MIS)'
                sampled.append(e)
                routes.append(Route(name, kind, 'sampled', why))
        self.mode = mode
        self.routes = routes
        self.exact = exact
        self.sampled = EmitterSet(scene, sampled, environment=not cache_env,
                                  surface=not cache_area)
        self.cached = EmitterSet(scene, cached, environment=cache_env, surface=cache_area)
        self.at_hits = EmitterSet(scene, sampled + cached, environment=True, surface=True)

    @staticmethod
    def none(scene: mi.Scene) -> 'LightRouting':
        """No light at all (``max_depth=1``: only emission seen directly)."""
        routing = LightRouting.__new__(LightRouting)
        routing.mode, routing.routes, routing.exact = 'none', [], []
        routing.sampled = routing.cached = routing.at_hits = EmitterSet(scene, [], False, False)
        return routing

    def summary(self) -> list:
        return [r.as_dict() for r in self.routes]

    def cached_emission(self, scene: mi.Scene, si: mi.SurfaceInteraction3f,
                        active) -> mi.Spectrum:
        """Emission of the *cached* emitters seen along the rays that found
        ``si`` (the environment where they escaped): what a record's
        hemisphere ray brings besides the light reflected at its hit."""
        if not self.cached.hittable:
            return mi.Spectrum(0.0)
        emitter = si.emitter(scene, active)
        mine = mi.Bool(active) & self.cached.contains(emitter)
        return dr.select(mine, emitter.eval(si, mine), 0.0)
