"""Filtering the sampled lights' direct light across pixels.

The direct light of an area light (or of any sampled emitter) is per-pixel
Monte Carlo: in a penumbra the rays of one pixel see different parts of
the light, and on a wall close to the light its distance and angles vary
over it.  That noise is the largest part of the Cornell box's error budget
at 1000^2 (docs/measurements.md, issue 30).  The light it estimates is
smooth across a surface, over distances of many pixels at the image sizes
where it matters (a penumbra is as wide as the light's image from the
occluder), and the G-buffer tells where a surface continues.  So, where the
direct light is diffuse reflection, it is *demodulated* by the rays' own
diffuse albedo (the reflected light over the albedo: the incident
irradiance over pi, smooth across texture edges), averaged over neighbouring
pixels of the same surface with a separable cross-bilateral filter, and
modulated again (as SVGF and Heitz et al.'s ratio estimators filter
demodulated shading; Schied et al. 2017, Heitz et al. 2018):

    F_p = sum_q g s u L_s,q / sum_q g s u rho_q,
    u(p, q) = exp(-(E_q - E_p)^2 / (2 k^2 (V_p + V_q))),   E = Y(L_s) / Y(rho)

with g a Gaussian of the pixel distance (sigma = radius / 2 + 1/2), u the
noise test (k = :data:`NOISE_SIGMAS`; V the variance of a pixel's E from
its own rays' luminance: neighbours are averaged where their difference is
what the rays' noise explains, so that a falloff the rays agree on is
kept, at the image's border too), and s(p, q) in {0, 1} the surface test:
q has diffuse-lit rays, its mean
shading normal within 25 degrees of p's (n_p . n_q > :data:`NORMAL_COS`),
and its mean position within :data:`PLANE_SLOPE` of p's tangent plane
relative to their distance (|(x_q - x_p) . n_p| < 0.1 |x_q - x_p|: a box's
top is not the floor behind it); a pixel whose rays' normals spread (the
length of their mean below :data:`ONE_SURFACE`: a crease, a silhouette) is
neither filtered nor a neighbour.  Two passes, rows then columns.  The pixel
keeps its own emission, its exact delta lights (hard shadows, no noise)
and the light on lobes that are not diffuse; only the sampled emitters'
diffuse reflection is replaced, ``rho_p F_p``.

The filter is biased where the light changes within its reach by about
the noise or less (a sharp penumbra, a contact shadow); its radius is the ``direct_filter`` setting,
chosen on time x error (docs/measurements.md).  Per pixel it needs the
sums of the direct-light rays that :func:`mi_splat.direct.direct_stage`
accumulates (:data:`SUMS`).  With a box filter the pixel's direct light is
then one value; with other filters each of the pixel's rays carries an
equal share of the filtered light in place of its own and is developed at
its own position.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from . import jit

NORMAL_COS = 0.9      # neighbours' mean shading normals within about 25 degrees
PLANE_SLOPE = 0.1     # a neighbour within about 6 degrees of the tangent plane
ONE_SURFACE = 0.995   # |mean of a pixel's ray normals| above this: one surface (10 degrees)
NOISE_SIGMAS = 2.0    # a neighbour's E within about this many standard deviations of the noise

# The per-pixel sums the filter reads, after the direct light's RGB and
# luminance moments: the sampled emitters' diffuse reflection L_s, the
# albedo rho of the rays that carry it, their position and shading normal,
# their count and the sum of the squares of L_s's luminance
SUMS = {'Ls': 3, 'rho': 3, 'p': 3, 'n': 3, 'count': 1, 'y2': 1}    # name: components
CHANNELS = sum(SUMS.values())


def gaussian_taps(radius: int) -> list:
    """Offsets and weights of one pass (unnormalised: the pass divides by
    the weights it accepts)."""
    sigma = radius / 2 + 0.5
    return [(d, math.exp(-d * d / (2 * sigma * sigma))) for d in range(-radius, radius + 1)]


def filter_direct(width: int, height: int, Ls: mi.Color3f, rho: mi.Color3f, p: mi.Point3f,
                  n: mi.Vector3f, count: mi.Float, y2: mi.Float, radius: int) -> mi.Color3f:
    """The sampled emitters' diffuse reflection per pixel (sums over each
    pixel's rays, as :data:`SUMS`), filtered: ``rho F`` of the module's
    equation, as sums over the same rays (so that the caller replaces
    ``Ls`` by it).  F is a ratio of filtered sums, sum w L_s / sum w rho
    over the neighbours, so that each pixel weighs as its rays and albedo
    (a refined pixel's four times the rays count four times; a colour
    channel that a neighbour does not reflect does not darken it).  Pixels
    with no diffuse-lit ray keep ``Ls``."""
    inv = dr.select(count > 0, dr.rcp(count), 0.0)
    x = mi.Point3f(p * inv)
    nn = dr.normalize(mi.Vector3f(n))
    # (a pixel whose rays meet surfaces of different normals, a crease or a
    # silhouette, is neither filtered nor a neighbour: the mean of its rays
    # would take one side's light over both)
    lit = (count > 0) & (dr.norm(n) * inv > ONE_SURFACE) & (mi.luminance(rho) > 0)
    # the variance of the pixel's E = Y(L_s) / Y(rho) from its own rays'
    # luminance: Var(mean Y) = (sum y^2 - (sum y)^2 / N) / (N (N - 1)), over
    # (Y(rho) / N)^2
    y, yr = mi.luminance(Ls), mi.luminance(rho)
    var_mean = dr.maximum(y2 - dr.square(y) * inv, 0.0) * inv / dr.maximum(count - 1.0, 1.0)
    var = dr.select(lit, var_mean * dr.square(count / yr), 0.0)
    dr.eval(x, nn, lit, var)
    guides = (x, nn, lit, var)
    sums = (Ls, rho)
    for horizontal in (True, False):
        sums = _pass(width, height, sums, guides, radius, horizontal)
    fLs, frho = sums
    out = mi.Color3f([dr.select(frho[c] > 0, rho[c] * fLs[c] / frho[c], Ls[c]) for c in range(3)])
    return dr.select(lit, out, Ls)


def _pass(width, height, sums, guides, radius, horizontal):
    """One pass of the cross-bilateral filter along rows or columns, over
    ``sums`` (L_s and rho per pixel) with the same weights."""
    x, nn, lit, var = guides
    i = dr.arange(mi.UInt32, width * height)
    v = jit.values(mi.Int32, w=width, h=height)
    k = jit.values(mi.Float, k=1.0 / (2 * NOISE_SIGMAS ** 2))
    row, col = jit.Divisor(width).divmod(i)
    row, col = mi.Int32(row), mi.Int32(col)
    E = mi.luminance(sums[0]) / dr.maximum(mi.luminance(sums[1]), 1e-30)
    dr.eval(E)
    acc = [mi.Color3f(0.0) for _ in sums]
    for d, g in gaussian_taps(radius):
        if horizontal:
            c, r = col + d, row
            inside = (c >= 0) & (c < v.w)
        else:
            c, r = col, row + d
            inside = (r >= 0) & (r < v.h)
        q = mi.UInt32(dr.select(inside, r * v.w + c, 0))
        ok = inside & lit & dr.gather(mi.Bool, lit, q, inside)
        xq = dr.gather(mi.Point3f, x, q, ok)
        nq = dr.gather(mi.Vector3f, nn, q, ok)
        dx = xq - x
        ok &= dr.dot(nn, nq) > NORMAL_COS
        ok &= dr.abs(dr.dot(dx, nn)) <= PLANE_SLOPE * dr.norm(dx)
        # the noise test: a difference the two pixels' noise explains
        dE = dr.gather(mi.Float, E, q, ok) - E
        spread = var + dr.gather(mi.Float, var, q, ok)
        # (the pixel itself, lit, passes every test with weight g)
        w = dr.select(ok, g * dr.exp(-dr.square(dE) * k.k / dr.maximum(spread, 1e-30)), 0.0)
        for j, s in enumerate(sums):
            acc[j] += w * dr.gather(mi.Color3f, s, q, ok)
    # (a pixel that nothing passes, not lit, keeps its own sums)
    out = tuple(dr.select(lit, a, s) for a, s in zip(acc, sums))
    dr.eval(out)
    return out
