"""Traced lobes: what records do not serve, by BSDF sampling per image sample.

Mirrors, transmission, null lobes, glossy lobes too sharp (or anisotropic,
or textured) for the HSH order, and BSDFs that ignore a context's lobe mask
(traced whole) get ``trace_samples`` BSDF samples per image sample; each
sample's ray brings the direct light where it lands, the cached emitters it
sees, and beyond ``max_depth`` 3 the records' light there by a gather where
they cover it, Mitsuba's ``path`` elsewhere (:mod:`mi_splat.transport`).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .brdf import NOT_DIFFUSE
from .gather import lookup
from .gbuffer import GBuffer
from .transport import chain_radiance


def traced_light(ctx, settings, kinds, sampler, gb: GBuffer, glossy: bool):
    """Glossy and specular reflection of indirect light at samples whose
    lobe is too sharp for the cache (``gb.traced``), by BSDF sampling:
    ``(light per sample, rays)``.  With ``max_depth`` > 3 a chain that
    reaches a surface the irradiance records cover takes its light beyond
    one bounce from them by a gather (``chain_gather``)."""
    if not (glossy and ctx.materials.traced):
        return mi.Color3f(0.0), 0
    count = int(dr.count(gb.traced)[0])
    if count == 0:
        return mi.Color3f(0.0), 0

    cache_lookup = None
    gathered = [k for k in kinds if k.gathered]
    if settings.chain_gather and gathered and ctx.record_settings.extra_bounces:
        cache_lookup = lookup(gathered[0].cache.records, gathered[0].weighting)

    def incident(s, ray, active):
        return chain_radiance(ctx.scene, ctx.routing, s, ray,
                              ctx.record_settings.extra_bounces, ctx.path, cache_lookup, active)
    # every lobe but the diffuse reflection records serve; every lobe of a
    # BSDF traced whole
    Lt = traced_lobes(ctx.scene, sampler, gb.o, gb.d, gb.traced & ~gb.whole,
                             settings.trace_samples, incident)
    if dr.any(gb.whole):
        Lt += traced_lobes(ctx.scene, sampler, gb.o, gb.d, gb.whole,
                                  settings.trace_samples, incident, mi.BSDFFlags.All)
    dr.eval(Lt)
    return mi.Color3f(Lt), count * settings.trace_samples * 2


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
