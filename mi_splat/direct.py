"""Direct lighting, each emitter by the estimator its route gives it
(:mod:`mi_splat.lights`).

* Exact delta lights: one evaluation and one shadow ray per light
  (:func:`exact_lights`).
* Sampled emitters: emitter sampling and BSDF sampling combined with
  multiple importance sampling (power heuristic), as in Mitsuba's
  ``direct`` integrator (:func:`sampled_lights`).  In the image the
  samples are stratified across the samples of each pixel
  (:class:`mi_splat.strata.PixelStrata`), so their error falls faster than 1/N for smooth
  light and soft shadows.

The same estimators serve three places: the image (Algorithm 2, "combine
with direct lighting", :func:`image_direct`), the hemisphere samples of
records, where the light reflected at each hit is its direct light only
(next-event estimation, :func:`hit_direct`), so that a record holds
first-bounce indirect light; and traced glossy lobes.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .brdf import NOT_DIFFUSE, OTHER_LOBES
from .lights import EmitterSet, LightRouting, shadow_ray
from . import direct_filter, gbuffer, jit, strata as st
from .strata import PixelStrata


def _power_heuristic(a, b):
    a2, b2 = dr.square(a), dr.square(b)
    return dr.select(a2 > 0, a2 / (a2 + b2), 0.0)


# ----------------------------------------------------------------------------
#                               Estimators
# ----------------------------------------------------------------------------

def exact_lights(scene: mi.Scene, lights: list, si, bsdf, ctx, active) -> mi.Spectrum:
    """Light reflected from each delta light of ``lights``, evaluated once
    with one shadow ray (the sample of a delta light is its only one)."""
    result = mi.Spectrum(0.0)
    for emitter in lights:
        ds, weight = emitter.sample_direction(si, mi.Point2f(0.5), active)
        ok = active & (ds.pdf != 0)
        infinite = mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite)
        ok &= ~scene.ray_test(shadow_ray(si, ds, infinite), ok)
        f = bsdf.eval(ctx, si, si.to_local(ds.d), ok)
        result += dr.select(ok, f * weight, 0.0)
    return result


def sampled_lights(scene: mi.Scene, lights: EmitterSet, si, bsdf, ctx, emitter_samples: int,
                   bsdf_samples: int, emitter_point, bsdf_point, active,
                   bsdf_where=None) -> mi.Spectrum:
    """Light reflected from the emitters of ``lights`` (lobes of ``ctx``):
    ``emitter_samples`` light samples with shadow rays and ``bsdf_samples``
    BSDF samples counting the members they hit, weighted by the power
    heuristic; with one count at zero the other strategy has weight one.

    ``emitter_point(j)`` gives the 2D point of light sample ``j``,
    ``bsdf_point(j)`` the (1D, 2D) point of BSDF sample ``j``: pure
    functions of ``j`` (the estimator's loops do not carry a sampler's
    state through them).  A strategy
    with no samples is not traced at all (a symbolic loop of zero
    iterations still costs its tracing on every call).  ``bsdf_where``
    (a mask, default everywhere): the lanes that take the BSDF samples;
    elsewhere the light samples alone carry the estimate (MIS weight one)."""
    if not lights:
        return mi.Spectrum(0.0)
    if not lights.hittable:
        bsdf_samples = 0
    return _sampled_lights(scene, lights, si, bsdf, ctx, emitter_samples, bsdf_samples,
                           emitter_point, bsdf_point, active, bsdf_where)


@dr.syntax
def _sampled_lights(scene, lights, si, bsdf, ctx, emitter_samples, bsdf_samples,
                    emitter_point, bsdf_point, active, bsdf_where=None):
    result = mi.Spectrum(0.0)
    counts = jit.values(mi.UInt32, e=emitter_samples, b=bsdf_samples)
    n_b_lane = counts.b if bsdf_where is None else dr.select(bsdf_where, counts.b, 0)
    n_e = mi.Float(counts.e)
    n_b = mi.Float(n_b_lane)

    # ---------------------- Emitter sampling ----------------------
    if emitter_samples > 0:
        i = mi.UInt32(0)
        while i < counts.e:
            ds, em_weight = lights.sample(scene, si, emitter_point(i), active)
            wo = si.to_local(ds.d)
            f, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active & (ds.pdf != 0))
            mis = dr.select(ds.delta, 1.0, _power_heuristic(n_e * ds.pdf, n_b * bsdf_pdf))
            result += dr.select(active & (ds.pdf != 0), f * em_weight * mis, 0.0) / n_e
            i += 1

    # ----------------------- BSDF sampling ------------------------
    if bsdf_samples > 0:
        j = mi.UInt32(0)
        while j < n_b_lane:
            u1, u2 = bsdf_point(j)
            bs, bsdf_weight = bsdf.sample(ctx, si, u1, u2, active)
            ok = active & (bs.pdf > 0)
            si_em = scene.ray_intersect(si.spawn_ray(si.to_world(bs.wo)), ok)
            emitter = si_em.emitter(scene, ok)
            ok &= lights.contains(emitter)
            Le = lights.eval(si_em, emitter, ok)
            delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            ds = mi.DirectionSample3f(scene, si_em, si)
            em_pdf = lights.pdf(si, ds, ok & ~delta)
            mis = dr.select(delta, 1.0, _power_heuristic(n_b * bs.pdf, n_e * em_pdf))
            result += dr.select(ok, bsdf_weight * Le * mis, 0.0) / n_b
            j += 1

    return result


def image_direct(scene: mi.Scene, sensor: mi.Sensor, grid, routing: LightRouting,
                 strata: PixelStrata, rays_per_sample: int, emitter_samples: int,
                 bsdf_samples: int, hide_emitters: bool, index=None, parts: bool = False):
    """Visible emission and direct light along ``rays_per_sample`` camera
    rays of its own per sample of ``grid`` (``strata``: a
    :class:`PixelStrata` over ``spp * rays_per_sample`` points per pixel),
    times the sensor's weight, and the rays' film positions: the direct
    light, where an image's contrast is (shadow edges, lights seen
    directly), anti-aliases on more samples than the cached light needs.
    With ``index`` (one ray each), of those samples of ``grid`` only.

    Exact delta lights and the sampled emitters are estimated for every
    lobe.  The cached emitters' light is left to the records, and, on the
    lobes no record serves (specular, transmission, glossy lobes too sharp
    for the cache), to the traced lobes (:func:`mi_splat.traced.traced_lobes`), whose rays
    count the cached emission they find.

    Returns the light, the rays' film positions and where the light samples
    alone estimate the sampled emitters (None: BSDF samples everywhere);
    with ``parts``, then also what :mod:`mi_splat.direct_filter` filters, by
    :data:`mi_splat.direct_filter.SUMS`: the sampled emitters' light where
    the surface reflects only diffusely (zero elsewhere), its diffuse
    albedo, position and shading normal (towards the viewer), and whether
    the ray carries such light (1 or 0).
    """
    ray, weight, pos = gbuffer.camera_rays(sensor, grid, strata, per_sample=rays_per_sample,
                                           index=index)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
    active = si.is_valid()
    bsdf = si.bsdf(ray)
    ctx = mi.BSDFContext()

    def emitter_point(group):
        return lambda j: mi.Point2f(*strata.point(j, max(emitter_samples, 1), group, 2))

    def bsdf_point(group):
        def point(j):
            u = strata.point(j, max(bsdf_samples, 1), group, 3)
            return u[0], mi.Point2f(u[1], u[2])
        return point

    result = mi.Spectrum(0.0) if hide_emitters else si.emitter(scene).eval(si)
    result += exact_lights(scene, routing.exact, si, bsdf, ctx, active)
    # BSDF samples where they can find an emitter that light samples find
    # badly: through lobes that are not diffuse, and near an emitter (a wide
    # solid angle); elsewhere a diffuse surface's BSDF sample rarely hits a
    # light, and its ray costs what the light sample's does
    where = None
    if emitter_samples > 0 and bsdf_samples > 0 and routing.sampled.hittable:
        where = ((bsdf.flags() & NOT_DIFFUSE) != 0) | routing.sampled.near(si.p)
    sampled = sampled_lights(scene, routing.sampled, si, bsdf, ctx, emitter_samples,
                             bsdf_samples, emitter_point(st.EMITTER), bsdf_point(st.BSDF), active,
                             where)
    result += sampled
    light_only = None if where is None else active & ~where
    out = (mi.Color3f(result * weight), pos, light_only)
    if not parts:
        return out
    diffuse = active & ((bsdf.flags() & NOT_DIFFUSE) == 0)
    rho = mi.Color3f(bsdf.eval_diffuse_reflectance(si, diffuse))
    front = mi.Frame3f.cos_theta(si.wi) > 0
    n = mi.Vector3f(dr.select(front, si.sh_frame.n, -si.sh_frame.n))
    return out + tuple(dr.select(diffuse, v, 0.0) for v in (
        mi.Color3f(sampled * weight), rho, mi.Point3f(si.p), n, mi.Float(1.0)))


def hit_direct(scene: mi.Scene, routing: LightRouting, sampler: mi.Sampler, si,
               active, emitters: EmitterSet | None = None) -> mi.Spectrum:
    """Next-event estimate at a record's hemisphere hit: the light reflected
    there from every delta light (exact) and one sample of the other
    emitters (the last vertex of the path: nothing is cached beyond it).
    Emission *at* ``si`` itself is not included.  ``emitters``: the sampled
    set (default ``routing.at_hits``, every emitter not exact; where the
    cache serves the hit, ``routing.sampled``: the cached emitters' light is
    the records')."""
    emitters = routing.at_hits if emitters is None else emitters
    bsdf = si.bsdf()
    ctx = mi.BSDFContext()
    result = exact_lights(scene, routing.exact, si, bsdf, ctx, active)
    # (Drawn outside the estimator's loop, which would not carry the
    # sampler's state)
    u = sampler.next_2d(active)
    # A light sample, and where the hit has lobes that are not diffuse
    # (a mirror, glass, a glossy lobe) a BSDF sample too, with MIS: a light
    # sample alone finds nothing through a delta lobe, and light that
    # reaches the hit through a mirror is still its direct light
    other = active & ((bsdf.flags() & OTHER_LOBES) != 0)
    result += sampled_lights(scene, emitters, si, bsdf, ctx, 1, 0, lambda j: u, None,
                             active & ~other)
    if routing.other_lobes:
        ub = (sampler.next_1d(other), sampler.next_2d(other))
        result += sampled_lights(scene, emitters, si, bsdf, ctx, 1, 1, lambda j: u,
                                 lambda j: ub, other)
    return result


def hit_rays(routing: LightRouting) -> int:
    """Shadow rays :func:`hit_direct` casts per hit (a BSDF sample's ray at
    hits with lobes that are not diffuse not counted)."""
    return len(routing.exact) + (1 if routing.at_hits else 0)


def direct_rays(routing: LightRouting, rays_per_sample: int, emitter_samples: int,
                bsdf_samples: int) -> int:
    """Rays the image's direct light casts per sample: camera rays and their
    light rays (a transmission lobe's extra estimate not counted)."""
    n = 1 + len(routing.exact)
    if routing.sampled:
        n += emitter_samples + (bsdf_samples if routing.sampled.hittable else 0)
    return n * rays_per_sample


# ----------------------------------------------------------------------------
#                       Adaptive sampling of the image
# ----------------------------------------------------------------------------

# A refined pixel gets this many times its rays (the direct light)
REFINE_FACTOR = 4

# eps of the relative error (img - ref)^2 / (ref^2 + eps) that scores renders
# (mi_splat.evaluation.metrics.relmse)
REFINE_EPS = 1e-2


def noisy_pixels(total, total_sq, n: int, bound: float) -> mi.Bool:
    """The pixels whose mean of ``n`` estimates (per pixel: their sum
    ``total`` and sum of squares ``total_sq``, luminance) has a relative
    variance above ``bound``: Var / (n (mean^2 + eps)), the squared relative
    error that the pixel's estimates leave, estimated from themselves.  With
    exact point lights these are the pixels across shadow edges and
    silhouettes, where the rays of one pixel see different light.  (The
    numbers are kernel inputs.)"""
    v = jit.values(mi.Float, n=n, n1=n - 1, bound_n=bound * n, eps=REFINE_EPS)
    mean = total / v.n
    var = dr.maximum(total_sq - total * mean, 0.0) / v.n1
    return var > v.bound_n * (dr.square(mean) + v.eps)


# ----------------------------------------------------------------------------
#                   The image's direct light, pixel by pixel
# ----------------------------------------------------------------------------

@dataclass
class ImageDirect:
    """The visible emission and direct light of a render (times the
    sensor's weight), in one of three forms: ``pixel``, per grid pixel, the
    mean of its rays (box filters, where every ray lies in its pixel);
    ``sample``, per image sample (one ray each, unrefined, other filters:
    the ray joins its sample); ``rays``, ``(L, positions, weights)`` of
    every ray, each developed at its own film position (other filters).
    ``refined`` counts the pixels that got more rays."""
    pixel: mi.Color3f | None = None
    sample: mi.Color3f | None = None
    rays: tuple | None = None
    refined: int = 0


def direct_stage(scene: mi.Scene, sensor: mi.Sensor, grid, routing: LightRouting,
                 rays_per_sample: int, emitter_samples: int, bsdf_samples: int,
                 hide_emitters: bool, refine: float, seed: int, counters,
                 filter_radius: int = 0) -> ImageDirect:
    """Visible emission and direct light on ``rays_per_sample`` camera rays
    per sample (``direct_supersampling``), each emitter by its route;
    sub-pixel positions and light samples stratified across each pixel's
    rays; then :data:`REFINE_FACTOR` times as many rays in the pixels whose
    rays disagree (``refine``: the bound of :func:`noisy_pixels`; 0 or one
    ray per pixel: none).

    One kernel casts every pixel's rays and sums them per pixel
    (:func:`_pixel_rays`), with the sums of luminance and its square that
    estimate the pixel's variance; then one for the refined pixels.  Rays with
    non-finite or negative light are set to zero and counted
    (``invalid_samples`` of ``counters``).  With ``filter_radius`` the
    sampled emitters' diffuse light is filtered across pixels
    (:mod:`mi_splat.direct_filter`) from the sums of the same kernels."""
    D = rays_per_sample
    spp = grid.spp
    bound = refine if D * spp > 1 else 0.0
    box = sensor.film().rfilter().is_box_filter()
    est = (routing, emitter_samples, bsdf_samples, hide_emitters, _seed_of(seed))
    v = jit.values(mi.UInt32, n=spp * D, zero=0)
    parts = filter_radius > 0 and bool(routing.sampled)
    if not box and D == 1 and not bound and not parts:
        # one ray per sample, at the sample's own position: it joins the sample
        L, _, light_only = image_direct(scene, sensor, grid, routing,
                                        _sample_strata(grid, seed, 1), 1, emitter_samples,
                                        bsdf_samples, hide_emitters)
        if light_only is not None:
            counters.add('direct_light_only', 1, light_only)
        L = _valid(L, counters)
        dr.eval(L)
        return ImageDirect(sample=L)
    pixels = grid.width * grid.height
    # (the first rays and the refinement's are one kernel: both read their
    # pixels from an array, and their ray counts and offsets are inputs)
    every = dr.arange(mi.UInt32, pixels)
    dr.make_opaque(every)
    store = None if box else _RayStore(pixels * spp * D, parts)
    acc = _PixelSums(pixels, parts)
    _pixel_rays(scene, sensor, grid, est, every, v.zero, spp * D, store, counters, acc)
    sums = acc.channels()
    noisy = noisy_pixels(sums[3], sums[4], spp * D, bound) if bound else None
    picked = jit.compress(noisy) if bound else None
    refined = dr.width(picked) if bound else 0
    n = jit.values(mi.Float, n=spp * D, nf=spp * D * REFINE_FACTOR)
    rays, more_store = n.n, None
    if refined:
        # the refined pixels' further rays: the points of their sequences
        # after the first spp D (stratified with those); a refined pixel's
        # sums are then over F times the rays
        n_more = spp * D * (REFINE_FACTOR - 1)
        more_store = None if box else _RayStore(refined * n_more, parts)
        _pixel_rays(scene, sensor, grid, est, picked, v.n, n_more, more_store, counters, acc)
        sums = acc.channels()
        rays = dr.select(noisy, n.nf, n.n)
    Ls = mi.Color3f(*sums[5:8]) if parts else 0.0
    filtered = direct_filter.filter_direct(
        grid.width, grid.height, Ls, mi.Color3f(*sums[8:11]), mi.Point3f(*sums[11:14]),
        mi.Vector3f(*sums[14:17]), sums[17], sums[18], filter_radius) if parts else 0.0
    if box:
        out = (mi.Color3f(*sums[:3]) + filtered - Ls) / rays
        dr.eval(out)
        return ImageDirect(pixel=out, refined=refined)
    if parts:
        # each ray's filtered part replaced by an equal share of its pixel's
        # filtered sum (a pixel whose rays all met the shadow takes its
        # neighbours' light; the rays' own differences, which a filter's
        # unequal weights would not cancel, are gone)
        share = filtered / rays
        dr.eval(share)
        store.replace(share, jit.Divisor(spp * D).div(dr.arange(mi.UInt32, pixels * spp * D)))
        if refined:
            entry = jit.Divisor(n_more).div(dr.arange(mi.UInt32, refined * n_more))
            more_store.replace(share, dr.gather(mi.UInt32, picked, entry))
    if not refined:
        return ImageDirect(rays=(store.L, store.pos, None))
    # each ray of a refined pixel weighs 1 / F, so that the filter's weighted
    # mean does not lean towards refined pixels
    count = pixels * spp * D
    w = dr.select(dr.gather(mi.Bool, noisy, jit.Divisor(spp * D).div(dr.arange(mi.UInt32, count))),
                  1.0 / REFINE_FACTOR, 1.0)
    w_more = dr.full(mi.Float, 1.0 / REFINE_FACTOR, dr.width(more_store.L.x))
    out = tuple(concat([a, b]) for a, b in ((store.L, more_store.L),
                                            (store.pos, more_store.pos), (w, w_more)))
    return ImageDirect(rays=out, refined=refined)


class _RayStore:
    """Where :func:`_pixel_rays` writes each ray's light and film position
    (ray m of entry i at ``i * count + m``), and with ``parts`` the part of
    its light that :mod:`mi_splat.direct_filter` filters."""

    def __init__(self, size: int, parts: bool = False):
        self.L = dr.empty(mi.Color3f, size)
        self.pos = dr.empty(mi.Point2f, size)
        self.Ls = dr.empty(mi.Color3f, size) if parts else None

    def replace(self, share: mi.Color3f, pixel: mi.UInt32):
        """Each ray's filtered part replaced by its pixel's ``share``."""
        self.L += dr.gather(mi.Color3f, share, pixel) - self.Ls
        self.Ls = None
        dr.eval(self.L)


def _seed_of(seed) -> int:
    """The stratification seed of a render seed."""
    return (int(seed) * 0x2545F491 + 0x3C6EF372) & 0xFFFFFFFF


def _sample_strata(grid, seed, per_sample):
    lane = dr.arange(mi.UInt32, grid.count * per_sample)
    if grid.first:
        lane += grid.dev.first * per_sample
    return PixelStrata(lane, grid.spp * per_sample, _seed_of(seed))


def _invalid(L) -> mi.Bool:
    """Where ``L`` has a non-finite or negative value."""
    bad = mi.Bool(False)
    for c in L:
        bad |= ~dr.isfinite(c) | (c < 0)
    return bad


def _valid(L, counters, active=True):
    """``L`` with non-finite or negative values set to zero, counted."""
    bad = _invalid(L)
    counters.add('invalid_samples', 1, bad & active)
    return dr.select(bad, 0.0, L)


class _PixelSums:
    """The per-pixel sums of the direct-light rays (:func:`_pixel_rays`
    adds to them): R, G, B, Y, Y^2, and with ``parts`` those that
    :mod:`mi_splat.direct_filter` reads (:data:`~mi_splat.direct_filter.SUMS`,
    their components in order), channel by channel per pixel."""

    def __init__(self, pixels: int, parts: bool):
        self.pixels, self.parts = pixels, parts
        self.K = 5 + (direct_filter.CHANNELS if parts else 0)
        # (host zeros: no launch)
        self.data = jit.host(mi.Float, np.zeros(self.K * pixels, np.float32))

    def add(self, values: list, pixel: mi.UInt32):
        for c, value in enumerate(values):
            dr.scatter_reduce(dr.ReduceOp.Add, self.data, value, pixel * self.K + c,
                              mode=dr.ReduceMode.Local)
        dr.eval(self.data)

    def channels(self) -> list:
        at = dr.arange(mi.UInt32, self.pixels) * self.K
        out = [dr.gather(mi.Float, self.data, at + c) for c in range(self.K)]
        dr.eval(out)
        return out


def _pixel_rays(scene, sensor, grid, est, pixels, first, count: int, store, counters,
                sums: _PixelSums):
    """Rays ``first .. first + count - 1`` of each entry of ``pixels`` (grid
    pixels, an evaluated array; points of the pixel's stratified sequence,
    continued past its first ``spp D`` for refinement), their light,
    luminance and squared luminance, and with ``sums.parts`` what the
    filter reads, added to their pixels' ``sums``; with ``store``, each
    ray's light and film position (and its filtered part).

    One lane per ray, a pixel's rays in consecutive lanes: a SIMD packet's
    rays start on one surface, meet one BSDF and aim at the same lights
    (one lane per pixel walking its rays in a loop took twice the time on
    Sponza, whose packets then spanned 16 pixels of a row); the sums are
    atomics that a packet first reduces over its lanes."""
    routing, emitter_samples, bsdf_samples, hide_emitters, seed = est
    n = dr.width(pixels)
    lane = dr.arange(mi.UInt32, n * count)
    entry, m = jit.Divisor(count).divmod(lane)
    pixel = dr.gather(mi.UInt32, pixels, entry)
    qg = pixel + jit.one(mi.UInt32, grid.first // grid.spp)     # the pixel in the whole film
    strata = PixelStrata.continued(qg, first + m, seed)
    L, pos, light_only, *filtered = image_direct(
        scene, sensor, grid, routing, strata, 1, emitter_samples, bsdf_samples, hide_emitters,
        index=pixel * grid.dev.spp, parts=sums.parts)  # (its first sample's position)
    if light_only is not None:
        counters.add('direct_light_only', 1, light_only)
    bad = _invalid(L)
    counters.add('invalid_samples', 1, bad)
    L = dr.select(bad, 0.0, L)
    filtered = [dr.select(bad, 0.0, v) for v in filtered]
    if store is not None:
        for i in range(3):
            dr.scatter(store.L[i], L[i], lane)
        for i in range(2):
            dr.scatter(store.pos[i], pos[i], lane)
        if store.Ls is not None:
            for i in range(3):
                dr.scatter(store.Ls[i], filtered[0][i], lane)
    y = mi.luminance(L)
    values = [L[0], L[1], L[2], y, y * y]
    for v in filtered:
        values += list(v) if isinstance(v, dr.ArrayBase) and dr.depth_v(v) > 1 else [v]
    if filtered:
        values.append(dr.square(mi.luminance(filtered[0])))
    sums.add(values, pixel)


def concat(arrays):
    """One Dr.Jit array (of any type) of ``arrays`` end to end (offsets as
    kernel inputs: the kernels are the same for any sizes)."""
    sizes = [dr.width(a) for a in arrays]
    out = dr.empty(type(arrays[0]), sum(sizes))
    start = 0
    for a, n in zip(arrays, sizes):
        dr.scatter(out, a, dr.arange(mi.UInt32, n) + jit.one(mi.UInt32, start))
        start += n
    return out
