"""Direct lighting: emitter sampling and BSDF sampling combined with multiple
importance sampling (power heuristic), as in Mitsuba's ``direct`` integrator.

The same estimator serves two places: the image (Algorithm 2, "combine with
direct lighting") and the hemisphere samples of records, where the light
reflected at each hit point is its direct light only (next-event estimation,
``bsdf_samples=0``), so that a record holds first-bounce indirect irradiance.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi


def _power_heuristic(a, b):
    a2, b2 = dr.square(a), dr.square(b)
    return dr.select(a2 > 0, a2 / (a2 + b2), 0.0)


@dr.syntax
def reflected_direct(scene: mi.Scene, sampler: mi.Sampler, si: mi.SurfaceInteraction3f,
                     emitter_samples: int, bsdf_samples: int, active: mi.Bool) -> mi.Spectrum:
    """Direct light reflected at ``si`` towards ``si.wi`` (all BSDF lobes).

    ``emitter_samples`` light samples with shadow rays and ``bsdf_samples``
    BSDF samples that may hit an emitter (or the environment), weighted by the
    power heuristic; with one of the counts at zero the other strategy has
    weight one.  Emission *at* ``si`` itself is not included.
    """
    ctx = mi.BSDFContext()
    bsdf = si.bsdf()
    active = mi.Bool(active) & si.is_valid()
    result = mi.Spectrum(0.0)
    n_e = mi.Float(emitter_samples)
    n_b = mi.Float(bsdf_samples)

    # ---------------------- Emitter sampling ----------------------
    # (A strategy with no samples is not traced at all: a symbolic loop of
    # zero iterations still costs its tracing on every call.)
    if emitter_samples > 0:
        i = mi.UInt32(0)
        while i < emitter_samples:
            ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(active), True,
                                                           active)
            wo = si.to_local(ds.d)
            f, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active & (ds.pdf != 0))
            mis = dr.select(ds.delta, 1.0, _power_heuristic(n_e * ds.pdf, n_b * bsdf_pdf))
            result += dr.select(active & (ds.pdf != 0), f * em_weight * mis, 0.0) / n_e
            i += 1

    # ----------------------- BSDF sampling ------------------------
    if bsdf_samples > 0:
        j = mi.UInt32(0)
        while j < bsdf_samples:
            bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(active),
                                          sampler.next_2d(active), active)
            ray = si.spawn_ray(si.to_world(bs.wo))
            si_em = scene.ray_intersect(ray, active & (bs.pdf > 0))
            Le = si_em.emitter(scene).eval(si_em, active & (bs.pdf > 0))
            delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            ds = mi.DirectionSample3f(scene, si_em, si)
            em_pdf = scene.pdf_emitter_direction(si, ds, active & ~delta)
            mis = dr.select(delta, 1.0, _power_heuristic(n_b * bs.pdf, n_e * em_pdf))
            result += dr.select(active & (bs.pdf > 0), bsdf_weight * Le * mis, 0.0) / n_b
            j += 1

    return result


def only_delta_emitters(scene: mi.Scene) -> bool:
    """Whether every emitter is a point or directional light (a BSDF sample
    then never reaches one, and emitter sampling alone is exact)."""
    delta = mi.EmitterFlags.DeltaPosition | mi.EmitterFlags.DeltaDirection
    return all(mi.has_flag(e.flags(), delta) for e in scene.emitters())


def direct_image(scene: mi.Scene, sampler: mi.Sampler, o: mi.Point3f, d: mi.Vector3f,
                 emitter_samples: int, bsdf_samples: int) -> mi.Spectrum:
    """Direct light reflected towards the camera along the G-buffer's rays.

    The camera rays are cast again here: that is cheaper than keeping full
    surface interactions (textures, frames, BSDF pointers) of every sample
    alive between the stages.
    """
    ray = mi.Ray3f(o, d)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
    return reflected_direct(scene, sampler, si, emitter_samples, bsdf_samples, si.is_valid())


GLOSSY_OR_SPECULAR = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection


@dr.syntax
def traced_reflection(scene: mi.Scene, sampler: mi.Sampler, o: mi.Point3f, d: mi.Vector3f,
                      active: mi.Bool, samples: int, incident) -> mi.Spectrum:
    """Indirect light reflected by the glossy and specular lobes along the
    camera rays, where ``active``: ``samples`` BSDF samples of those lobes
    only, each ray's incident radiance given by ``incident(sampler, ray,
    active)`` (which excludes emission at its hit: direct light has it)."""
    ray = mi.Ray3f(o, d)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True, active=active)
    active = mi.Bool(active) & si.is_valid()
    bsdf = si.bsdf()
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, GLOSSY_OR_SPECULAR)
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
