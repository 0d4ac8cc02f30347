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
    record serves).  A small bright part of an environment (the sun of a
    ``sunsky``, a sun baked into an ``envmap``) is split off and *sampled*
    instead (:func:`split_environment`): a record's few hundred rays would
    catch it now and then, and interpolate blotches.  Only where the cache is
    used (``max_depth`` of 3 or more); otherwise environments are sampled.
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
import numpy as np

from .brdf import OTHER_LOBES

MODES = ('auto', 'exact', 'sample', 'cache')
MAX_EXACT = 8      # most delta lights evaluated one by one per sample
DELTA = mi.EmitterFlags.DeltaPosition | mi.EmitterFlags.DeltaDirection


# A point within this many bounding radii of an emitter's shape may see it
# under a solid angle wide enough that BSDF sampling helps a diffuse surface
# (EmitterSet.near); over MAX_NEAR_TESTS emitters every point counts as near
NEAR_LIGHT = 4.0
MAX_NEAR_TESTS = 8


def is_delta(emitter) -> bool:
    return mi.has_flag(emitter.flags(), DELTA)


def is_environment(emitter) -> bool:
    return mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite) and not is_delta(emitter)


class EmitterSet:
    """Emitters estimated together, sampled with probabilities proportional
    to their ``sampling_weight`` (as Mitsuba's scene does).

    ``members`` are the emitters the set samples and evaluates; they may be
    stand-ins that are not in the scene (the parts of a split environment
    map, :func:`split_environment`).  A ray that escapes reaches the scene's
    environment: it counts for the set through ``environment``, the member
    that stands for it (``None``: the environment is not in the set).  A
    ray that hits an emitter on a shape counts where ``surface``.  Delta
    members are never hit."""

    def __init__(self, members: list, environment=None, surface: bool = False,
                 peaked: tuple = ()):
        self.members = list(members)
        self.environment, self.surface = environment, surface
        self.peaked = list(peaked)      # members that are an environment's peak (a sun)
        if not self.members:
            return
        # (one member is called directly, its code inlined in the kernel: a
        # call through a one-wide pointer array would be a *direct callable*,
        # whose name can clash with an indirect callable's of the same kernel
        # (LLVM then rejects the module, "invalid redefinition of function";
        # docs/engineering-notes.md), and a two-wide one an indirect call)
        self.ptrs = mi.EmitterPtr(self.members) if len(self.members) > 1 else None
        weights = [float(e.sampling_weight()) for e in self.members]
        self.total_weight = sum(weights)
        self.distr = mi.DiscreteDistribution(mi.Float(weights))
        if environment is not None:
            self.env_pmf = float(environment.sampling_weight()) / self.total_weight

    def __len__(self) -> int:
        return len(self.members)

    def near(self, p: mi.Point3f) -> mi.Bool:
        """Per lane: whether ``p`` may see a member under a wide solid angle,
        where BSDF sampling finds it better than light sampling: within
        :data:`NEAR_LIGHT` bounding radii of a shape's emitter, or anywhere
        for a member that is neither on a shape nor a delta light nor
        peaked (an environment sampled directly, whose light comes from
        everywhere).  Far from small emitters a diffuse surface's BSDF
        sample rarely hits one, and its ray costs as much as the light's."""
        near = mi.Bool(False)
        if len(self.members) > MAX_NEAR_TESTS:
            return mi.Bool(True)
        for e in self.members:
            shape = e.get_shape()
            if shape is not None:
                box = shape.bbox()
                c, r = box.center(), 0.5 * dr.norm(box.max - box.min)
                near |= dr.squared_norm(p - mi.Point3f(c)) < dr.square(NEAR_LIGHT * r)
            elif not is_delta(e) and not any(e is x for x in self.peaked):
                return mi.Bool(True)
        return near

    def __bool__(self) -> bool:
        return bool(self.members)

    @property
    def hittable(self) -> bool:
        """Whether a ray can hit a member (it has a non-delta member)."""
        return any(not is_delta(e) for e in self.members)

    def contains(self, emitter: mi.EmitterPtr) -> mi.Bool:
        """Per lane: whether the (hit) ``emitter`` of the scene counts for
        the set."""
        if not self.hittable:
            return mi.Bool(False)
        env = emitter.is_environment()
        return (emitter != None) & ((env & (self.environment is not None))  # noqa: E711
                                    | (~env & self.surface))

    def eval(self, si, emitter: mi.EmitterPtr, active) -> mi.Spectrum:
        """Radiance of the (hit) scene ``emitter`` as the set counts it
        (the environment through its stand-in)."""
        if self.environment is None:
            return emitter.eval(si, active)
        env = emitter.is_environment()
        return dr.select(env, self.environment.eval(si, active & env),
                         emitter.eval(si, active & ~env))

    def sample(self, scene: mi.Scene, si, u: mi.Point2f, active):
        """One emitter sample: an emitter chosen by its weight (``u.x``,
        reused), a direction on it, and its visibility by a shadow ray.
        Returns the direction sample (``pdf`` including the selection) and
        the emitted radiance over that pdf, zero where occluded."""
        index, ux, pmf = self.distr.sample_reuse_pmf(u.x, active)
        emitter = self.members[0] if self.ptrs is None else \
            dr.gather(mi.EmitterPtr, self.ptrs, index, active)
        ds, weight = emitter.sample_direction(si, mi.Point2f(ux, u.y), active)
        ok = active & (ds.pdf != 0)
        infinite = mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite)
        ok &= ~scene.ray_test(shadow_ray(si, ds, infinite), ok)
        ds.pdf *= pmf
        return ds, dr.select(ok, weight / pmf, 0.0)

    def pdf(self, si, ds: mi.DirectionSample3f, active) -> mi.Float:
        """Solid-angle density with which :meth:`sample` picks the direction
        of ``ds``, a direction sample of a hit scene emitter that the set
        contains (zero where ``active`` is false)."""
        emitter = ds.emitter
        pdf = emitter.sampling_weight() / self.total_weight \
            * emitter.pdf_direction(si, ds, active)
        if self.environment is not None:
            env = emitter.is_environment()
            pdf = dr.select(env, self.env_pmf * self.environment.pdf_direction(
                si, ds, active & env), pdf)
        return dr.select(active, pdf, 0.0)


# ----------------------------------------------------------------------------
#              Environment maps: a smooth part and a peaked part
# ----------------------------------------------------------------------------

# A record's hemisphere rays see the smooth part of an environment map; the
# part's relative variance per ray (cosine-weighted, averaged over normals)
# over the rays' count is the relative variance of the record's estimate,
# which interpolation spreads into low-frequency blotches.  The map is split
# at the largest of PEAK_RATIOS (times its mean radiance) that brings that
# below RECORD_RELVAR (docs/measurements.md, "Environment light without
# blotches": museum.exr's windows between 3x and 20x its mean carry 55% of
# its power; 20x left blurred errors 5-15x path's)
PEAK_RATIOS = (64.0, 32.0, 16.0, 8.0, 6.0, 4.0, 3.0, 2.0, 1.5)
RECORD_RELVAR = 2.5e-3
MIN_PEAK_SHARE = 0.01    # a sun split off a sunsky carries at least this share of the power
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
_POOLED_ROWS = 128       # the variance is estimated on the map pooled to at most this many rows


def split_environment(scene: mi.Scene, emitter, record_rays: int = 512):
    """An environment as a smooth part and a peaked part (a sun, bright
    windows), so that the records gather the smooth part and the peaked one is
    sampled per pixel: bright regions are what a record's ``record_rays``
    rays resolve worst.

    * ``envmap``: the peaked part is the texels brighter than the largest
      ratio of :data:`PEAK_RATIOS` times the map's mean radiance (over solid
      angle) for which the smooth part's relative variance per ray
      (:func:`record_relvar`) over ``record_rays`` is at most
      :data:`RECORD_RELVAR`; where none is, the ratio that lowers it most,
      if it halves it (a smooth sky with a dim lower half stays whole).  The
      two parts are envmaps of complementary texels, so their bilinear
      lookups sum to the original's exactly.
    * ``sunsky``: its sky and its sun, as two ``sunsky`` emitters with the
      other's scale at zero (kept only where they sum to the original, which
      is checked).

    Returns ``(smooth, peaked, share, what)``, ``share`` the peaked part's
    share of the power and ``what`` a description of it, or ``None`` where
    there is no such peak (``constant``, a smooth map, or another emitter)."""
    if emitter.class_name() == 'SunskyEmitter':
        return _split_sunsky(scene, emitter)
    if emitter.class_name() != 'EnvironmentMapEmitter':
        return None
    params = mi.traverse(emitter)
    data = np.array(params['data'])[:, 1:-1]      # (envmap pads one column each side)
    lum = data[..., :3] @ _LUMINANCE
    h = lum.shape[0]
    solid = np.sin((np.arange(h) + 0.5) / h * np.pi)[:, None] * np.ones_like(lum)
    power = np.sum(lum * solid)
    mean = power / np.sum(solid)
    bound = RECORD_RELVAR * record_rays
    whole = record_relvar(lum)
    if not power > 0 or whole <= bound:
        return None
    best = None
    for ratio in PEAK_RATIOS:
        v = record_relvar(np.where(lum > ratio * mean, 0.0, lum))
        if best is None or v < best[1]:
            best = ratio, v
        if v <= bound:
            break
    ratio, v = best
    if v > bound and v > 0.5 * whole:
        return None
    peaked = lum > ratio * mean
    share = float(np.sum((lum * solid)[peaked]) / power)
    to_world = _scalar_transform(params['to_world'])
    scale = float(np.array(params['scale']).ravel()[0])

    def part(mask):
        img = np.where(mask[..., None], data, 0.0).astype(np.float32)
        e = mi.load_dict({'type': 'envmap', 'bitmap': mi.Bitmap(img), 'scale': scale,
                          'to_world': to_world})
        e.set_scene(scene)
        return e
    return part(~peaked), part(peaked), share, \
        f'texels > {ratio:g}x the mean; records\' variance per ray {whole:.2f} -> {v:.2f}'


def _normals() -> np.ndarray:
    v = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
                  if (x, y, z) != (0, 0, 0)], dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def record_relvar(lum: np.ndarray) -> float:
    """Relative variance per ray of a cosine-weighted estimate of the
    irradiance from a lat-long radiance map ``lum`` (rows: polar angle), for
    the 26 normals of a cube's faces, edges and corners, averaged with their
    irradiance as weight: ``pi * int L^2 cos / (int L cos)^2 - 1``.  The map
    is pooled to at most :data:`_POOLED_ROWS` rows first (L and L^2 pooled
    apart, so a sun smaller than a pooled texel keeps its variance)."""
    h, w = lum.shape
    f = max(1, -(-h // _POOLED_ROWS))
    hh, ww = h // f * f, w // f * f
    solid = np.sin((np.arange(h) + 0.5) / h * np.pi)[:hh, None]

    def pool(a):
        return (a[:hh, :ww] * solid).reshape(hh // f, f, ww // f, f).sum(axis=(1, 3))
    L1, L2 = pool(lum), pool(lum * lum)
    sa = pool(np.ones_like(lum))
    theta = (np.arange(hh // f) + 0.5) / (hh // f) * np.pi
    phi = (np.arange(ww // f) + 0.5) / (ww // f) * 2 * np.pi
    d = np.stack(np.broadcast_arrays(np.sin(theta)[:, None] * np.cos(phi)[None],
                                     np.cos(theta)[:, None], np.sin(theta)[:, None]
                                     * np.sin(phi)[None]), -1).reshape(-1, 3)
    cos = np.maximum(d @ _normals().T, 0.0)                 # (texels, normals)
    E1, E2, C = L1.ravel() @ cos, L2.ravel() @ cos, sa.ravel() @ cos
    rel = E2 * C / np.maximum(E1, 1e-30) ** 2 - 1.0
    return float(np.sum(rel * E1) / max(np.sum(E1), 1e-30))


def _scalar_transform(transform) -> mi.ScalarTransform4f:
    return mi.ScalarTransform4f(np.array(transform.matrix).reshape(4, 4))


def _split_sunsky(scene: mi.Scene, emitter):
    params = mi.traverse(emitter)
    first = lambda key: float(np.array(params[key]).ravel()[0])  # noqa: E731
    common = {'type': 'sunsky', 'to_world': _scalar_transform(params['to_world']),
              'sun_direction': mi.ScalarVector3f(*np.array(params['sun_direction']).ravel()[:3]),
              'turbidity': first('turbidity'), 'albedo': first('albedo.value')}
    try:
        sky = mi.load_dict({**common, 'sun_scale': 0.0, 'sky_scale': first('sky_scale')})
        sun = mi.load_dict({**common, 'sky_scale': 0.0, 'sun_scale': first('sun_scale')})
    except Exception:  # noqa: BLE001  (parameters this rebuild does not know)
        return None
    for e in (sky, sun):
        e.set_scene(scene)
    # Keep the split only if the parts add up to the original, over the
    # sphere and over the sun (sampled by the sun part)
    n = 1 << 14
    rng = np.random.default_rng(7)
    u = mi.Point2f(rng.random((2, n)).astype(np.float32))
    it = dr.zeros(mi.Interaction3f, n)
    ds, w = sun.sample_direction(it, u, True)
    valid = np.array(ds.pdf) > 0
    directions = [mi.warp.square_to_uniform_sphere(u), ds.d]
    for d, where in zip(directions, (np.ones(n, bool), valid)):
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = -d
        whole = np.array(emitter.eval(si))[:, where]
        parts = np.array(sun.eval(si) + sky.eval(si))[:, where]
        off = ~np.isclose(whole, parts, rtol=1e-3, atol=1e-6 * max(whole.max(), 1e-30))
        if np.mean(np.any(off, axis=0)) > 0.005:    # (the disc's rim may round apart)
            return None
    sun_power = float(np.mean(np.where(valid, np.array(w)[0], 0.0)))
    sky_si = dr.zeros(mi.SurfaceInteraction3f, n)
    sky_si.wi = -directions[0]
    sky_power = float(np.mean(np.array(sky.eval(sky_si))[0])) * 4 * np.pi
    share = sun_power / max(sun_power + sky_power, 1e-30)
    return (sky, sun, share, 'its sun') if share >= MIN_PEAK_SHARE else None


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

    def __init__(self, scene: mi.Scene, mode: str = 'auto', cache_enabled: bool = True,
                 record_rays: int = 512):
        if mode not in MODES:
            raise ValueError(f"radiance_cache_splat: 'direct_light' must be one of "
                             f"{', '.join(repr(m) for m in MODES)}, got {mode!r}")
        emitters = list(scene.emitters())
        deltas = [e for e in emitters if is_delta(e)]
        exact_ok = mode != 'sample' and len(deltas) <= MAX_EXACT
        cache_env = mode in ('auto', 'cache') and cache_enabled
        cache_area = mode == 'cache' and cache_enabled
        routes, exact, sampled, cached = [], [], [], []
        env_sampled = env_cached = None      # the members standing for the environment
        peaks = []
        for i, e in enumerate(emitters):
            route = lambda how, why: routes.append(  # noqa: E731
                Route(e.id() or f'emitter_{i}', e.class_name(), how, why))
            if is_delta(e):
                if exact_ok:
                    exact.append(e)
                    route('exact', 'delta light: one shadow ray per sample')
                else:
                    sampled.append(e)
                    route('sampled', f'{len(deltas)} delta lights > {MAX_EXACT}: sampled'
                          if mode != 'sample' else "direct_light='sample'")
            elif is_environment(e) and cache_env:
                split = split_environment(scene, e, record_rays)
                if split is None:
                    cached.append(e)
                    env_cached = e
                    route('cached', 'environment: escaping record rays gather it')
                else:
                    smooth, peaked, share, what = split
                    cached.append(smooth)
                    sampled.append(peaked)
                    peaks.append(peaked)
                    env_cached, env_sampled = smooth, peaked
                    route('cached', f'environment, smooth part ({1 - share:.1%} of its '
                                    'power): escaping record rays gather it')
                    route('sampled', f'environment, peaked part ({what}: {share:.1%} of its '
                                     'power): sampled')
            elif cache_area and not is_environment(e):
                cached.append(e)
                route('cached', "direct_light='cache': record rays that hit it gather it")
            else:
                if is_environment(e):
                    env_sampled = e
                sampled.append(e)
                route('sampled', "direct_light='sample'" if mode == 'sample' else
                      ('environment, sampled: no cache at this max_depth' if not cache_enabled
                       else f"direct_light='{mode}'") if is_environment(e) else
                      'area light: stratified emitter samples, and BSDF samples (MIS) on '
                      'lobes that are not diffuse and near the light')
        self.mode = mode
        self.routes = routes
        self.exact = exact
        self.sampled = EmitterSet(sampled, env_sampled, surface=not cache_area, peaked=peaks)
        self.cached = EmitterSet(cached, env_cached, surface=cache_area)
        # At a record's hit every emitter not exact is sampled, as the scene has it
        others = [e for e in emitters if not any(e is x for x in exact)]
        self.at_hits = EmitterSet(others, scene.environment(), surface=True)
        # Whether some surface has lobes that are not diffuse (mirrors,
        # glass, glossy lobes): next-event estimates at hits then add a BSDF
        # sample there (mi_splat.direct.hit_direct)
        self.other_lobes = any(sh.bsdf() is not None and sh.bsdf().flags() & OTHER_LOBES
                               for sh in scene.shapes())

    @staticmethod
    def none() -> 'LightRouting':
        """No light at all (``max_depth=1``: only emission seen directly)."""
        routing = LightRouting.__new__(LightRouting)
        routing.mode, routing.routes, routing.exact = 'none', [], []
        routing.sampled = routing.cached = routing.at_hits = EmitterSet([])
        routing.other_lobes = False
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
        return dr.select(mine, self.cached.eval(si, emitter, mine), 0.0)
