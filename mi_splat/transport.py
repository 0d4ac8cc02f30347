"""Light transport along one ray, shared by records and traced lobes."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .brdf import NOT_DIFFUSE
from .direct import hit_direct
from .gather import gather
from .gbuffer import record_surface


def incident_radiance_and_distance(scene, routing, sampler, ray, extra_bounces,
                                   path_integrator, active=True):
    """Radiance arriving along hemisphere rays: the emission of the cached
    emitters seen along them (``routing``, :mod:`mi_splat.lights`), and the
    direct light reflected at the hit (NEE: exact delta lights, one sample of
    the others); never the emission of the hit's own non-cached emitter.  With
    ``extra_bounces > 0`` the light reflected after further bounces is added:
    a BSDF-sampled ray leaves the hit, Mitsuba's ``path`` integrator gives the
    radiance along it, and the emission at its first vertex (light the NEE
    above has already counted) is subtracted exactly.
    """
    si = scene.ray_intersect(ray, active)
    hit = si.is_valid()
    L = hit_direct(scene, routing, sampler, si, hit)
    L += routing.cached_emission(scene, si, active)
    if extra_bounces > 0:
        L += _beyond(scene, sampler, ray, si, hit, path_integrator, mi.BSDFContext())
    return L, dr.select(hit, si.t, dr.inf), hit


def _beyond(scene, sampler, ray, si, active, path_integrator, ctx):
    """The light ``si`` reflects after more than one bounce, through the
    lobes of ``ctx``: a BSDF-sampled ray leaves it, Mitsuba's ``path``
    gives the radiance along it, less the emission at its first vertex
    (which the next-event estimate at ``si`` has counted)."""
    bsdf = si.bsdf(ray)
    bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active),
                             active)
    follow = active & (bs.pdf > 0)
    ray_next = si.spawn_ray(si.to_world(bs.wo))
    si_next = scene.ray_intersect(ray_next, follow)
    Le_next = si_next.emitter(scene).eval(si_next, follow)
    L_next, _, _ = path_integrator.sample(scene, sampler, ray_next, None, follow)
    return dr.select(follow, weight * (L_next - Le_next), 0.0)


def chain_radiance(scene, routing, sampler, ray, extra_bounces, path_integrator, lookup,
                   active=True):
    """Radiance arriving along rays that leave a camera path's vertex
    through a traced lobe (a mirror, glass): :func:`cached_incident`
    without the distances."""
    L, _, _ = cached_incident(scene, routing, sampler, mi.Ray3f(ray), extra_bounces,
                              path_integrator, lookup, active)
    return L


def cached_incident(scene, routing, sampler, ray, extra_bounces, path_integrator, lookup,
                    active=True):
    """:func:`incident_radiance_and_distance` where a cache can serve the
    surface a ray reaches: where that surface receives irradiance records
    and the cache covers it, its diffuse light beyond one bounce comes from
    the records by a *gather* (:func:`mi_splat.gather.gather`: Eqs. 1 and 8
    at that point; the next-event estimate there then leaves out the cached
    emitters, whose light the records hold), and only its other lobes go on
    with ``path``; elsewhere ``path`` carries all of it.  ``lookup``:
    :func:`mi_splat.gather.lookup`, or None (no cache)."""
    if lookup is None or extra_bounces == 0:
        return incident_radiance_and_distance(scene, routing, sampler, ray, extra_bounces,
                                              path_integrator, active)
    si = scene.ray_intersect(ray, active)
    hit = si.is_valid()
    records, grid, weighting = lookup
    bsdf = si.bsdf(ray)
    rho, served, n = record_surface(si, bsdf, hit)
    E, w = gather(records, grid, weighting, si.p, n, served)
    covered = served & (w >= weighting.coverage)
    L = hit_direct(scene, routing, sampler, si, hit & ~covered)
    L += hit_direct(scene, routing, sampler, si, covered, routing.sampled)
    L += routing.cached_emission(scene, si, active)
    L += dr.select(covered, rho * dr.inv_pi * E, 0.0)                  # Eq. (6)
    other = mi.BSDFContext(mi.TransportMode.Radiance, NOT_DIFFUSE)
    L += _beyond(scene, sampler, ray, si, covered, path_integrator, other)
    L += _beyond(scene, sampler, ray, si, hit & ~covered, path_integrator, mi.BSDFContext())
    return L, dr.select(hit, si.t, dr.inf), hit
