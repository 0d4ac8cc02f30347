"""Light transport along one ray, shared by records and traced lobes."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .direct import hit_direct


def incident_radiance(scene, routing, sampler, ray, extra_bounces, path_integrator,
                      active=True):
    """Radiance arriving along ``ray`` *excluding* the emission at its hit
    that direct light counts (see :func:`incident_radiance_and_distance`);
    zero where ``active`` is false."""
    L, _, _ = incident_radiance_and_distance(scene, routing, sampler, mi.Ray3f(ray),
                                             extra_bounces, path_integrator, active)
    return L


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
        bsdf = si.bsdf(ray)
        bs, weight = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(hit),
                                 sampler.next_2d(hit), hit)
        follow = hit & (bs.pdf > 0)
        ray_next = si.spawn_ray(si.to_world(bs.wo))
        si_next = scene.ray_intersect(ray_next, follow)
        Le_next = si_next.emitter(scene).eval(si_next, follow)
        L_next, _, _ = path_integrator.sample(scene, sampler, ray_next, None, follow)
        L += dr.select(follow, weight * (L_next - Le_next), 0.0)
    return L, dr.select(hit, si.t, dr.inf), hit


