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

import drjit as dr
import mitsuba as mi

from .brdf import NOT_DIFFUSE, OTHER_LOBES
from .lights import EmitterSet, LightRouting, shadow_ray
from . import gbuffer, strata as st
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
                   bsdf_samples: int, emitter_point, bsdf_point, active) -> mi.Spectrum:
    """Light reflected from the emitters of ``lights`` (lobes of ``ctx``):
    ``emitter_samples`` light samples with shadow rays and ``bsdf_samples``
    BSDF samples counting the members they hit, weighted by the power
    heuristic; with one count at zero the other strategy has weight one.

    ``emitter_point(j)`` gives the 2D point of light sample ``j``,
    ``bsdf_point(j)`` the (1D, 2D) point of BSDF sample ``j``: pure
    functions of ``j`` (the estimator's loops do not carry a sampler's
    state through them).  A strategy
    with no samples is not traced at all (a symbolic loop of zero
    iterations still costs its tracing on every call)."""
    if not lights:
        return mi.Spectrum(0.0)
    if not lights.hittable:
        bsdf_samples = 0
    return _sampled_lights(scene, lights, si, bsdf, ctx, emitter_samples, bsdf_samples,
                           emitter_point, bsdf_point, active)


@dr.syntax
def _sampled_lights(scene, lights, si, bsdf, ctx, emitter_samples, bsdf_samples,
                    emitter_point, bsdf_point, active):
    result = mi.Spectrum(0.0)
    n_e = mi.Float(emitter_samples)
    n_b = mi.Float(bsdf_samples)

    # ---------------------- Emitter sampling ----------------------
    if emitter_samples > 0:
        i = mi.UInt32(0)
        while i < emitter_samples:
            ds, em_weight = lights.sample(scene, si, emitter_point(i), active)
            wo = si.to_local(ds.d)
            f, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active & (ds.pdf != 0))
            mis = dr.select(ds.delta, 1.0, _power_heuristic(n_e * ds.pdf, n_b * bsdf_pdf))
            result += dr.select(active & (ds.pdf != 0), f * em_weight * mis, 0.0) / n_e
            i += 1

    # ----------------------- BSDF sampling ------------------------
    if bsdf_samples > 0:
        j = mi.UInt32(0)
        while j < bsdf_samples:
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
                 bsdf_samples: int, hide_emitters: bool, index=None) -> mi.Spectrum:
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
    for the cache), to the traced lobes (:func:`traced_lobes`), whose rays
    count the cached emission they find.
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
    result += sampled_lights(scene, routing.sampled, si, bsdf, ctx, emitter_samples,
                             bsdf_samples, emitter_point(st.EMITTER), bsdf_point(st.BSDF), active)
    return mi.Color3f(result * weight), pos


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
    silhouettes, where the rays of one pixel see different light."""
    mean = total / n
    var = dr.maximum(total_sq - total * mean, 0.0) / (n - 1)
    return var > bound * n * (dr.square(mean) + REFINE_EPS)


@dr.syntax
def traced_lobes(scene: mi.Scene, sampler: mi.Sampler, o: mi.Point3f, d: mi.Vector3f,
                 active: mi.Bool, samples: int, incident, lobes=NOT_DIFFUSE) -> mi.Spectrum:
    """Indirect light that the BSDF's ``lobes`` (by default every lobe but
    the diffuse reflection records serve: specular and glossy reflection,
    transmission, null) send along the camera rays, where ``active``:
    ``samples`` BSDF samples of those lobes only, each ray's incident
    radiance given by ``incident(sampler, ray, active)`` (which excludes
    the emission that direct light has at its hit, includes the cached
    emitters' (:meth:`mi_splat.lights.LightRouting.cached_emission`), and
    follows the path further where ``max_depth`` allows)."""
    ray = mi.Ray3f(o, d)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True, active=active)
    active = mi.Bool(active) & si.is_valid()
    bsdf = si.bsdf()
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, lobes)
    result = mi.Spectrum(0.0)
    i = mi.UInt32(0)
    while i < samples:
        bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active),
                                 active)
        follow = active & (bs.pdf > 0) & dr.any(weight != 0)
        L = incident(sampler, si.spawn_ray(si.to_world(bs.wo)), follow)
        result += dr.select(follow, weight * L, 0.0) / samples
        i += 1
    return result
