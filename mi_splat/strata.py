"""Stratified sample points across the samples of a pixel.

Mitsuba's default ``independent`` sampler draws every sample of a pixel on
its own; the error of an estimate over a pixel's ``spp`` samples then falls
as 1/N.  The sub-pixel positions of the G-buffer (anti-aliasing) and the
light samples of the direct-light stage use :class:`PixelStrata` instead,
so that a pixel's samples cover their domain evenly and the error of smooth
integrands, penumbrae and edges falls faster.
"""

from __future__ import annotations

import mitsuba as mi

from . import jit


# Groups of dimensions (each takes up to four coordinates)
PIXEL, APERTURE, EMITTER, BSDF = 0, 1, 2, 3

# Each group of dimensions is a Kronecker sequence frac(m alpha) of its own,
# in 32-bit fixed point (alpha times 2^32).  The groups' alphas must be
# linearly independent over the rationals, together with 1: the points of
# a pixel then fill the joint space of all groups (Weyl), and a pixel's
# estimate converges to its integral.  Two groups with the same alphas pair
# each point with the same point of the other group (a light sample would
# sit at a fixed offset from the sub-pixel position): the estimate then
# converges, per pixel, to an integral along a line of that space, unbiased
# only on average over pixels (measured: a glossy sphere's highlight 7%
# dark at 256 and at 1024 spp, tests/test_strata.py).
#   R_d sequences (Roberts 2018): the inverse powers of the generalised
#   golden ratio phi_d (x^(d+1) = x + 1): phi_2 (cubic) for the sub-pixel
#   position, phi_3 (quartic) for the BSDF samples;
#   Richtmyer sequences: frac(sqrt(p)) of distinct primes p (square roots of
#   square-free numbers are independent over Q, and of the two fields above,
#   which have no quadratic subfield) for the light samples and the aperture.
_R2 = (3242174889, 2447445414)                  # phi_2 = 1.324717957...
_R3 = (3518319155, 2882110345, 2360945575)      # phi_3 = 1.220744084...
_SQRT_2_3 = (1779033703, 3144134277)            # frac(sqrt 2), frac(sqrt 3)
_SQRT_19_23 = (1541459225, 3418070365)          # frac(sqrt 19), frac(sqrt 23)
ALPHAS = {PIXEL: _R2, APERTURE: _SQRT_19_23, EMITTER: _SQRT_2_3, BSDF: _R3}


class PixelStrata:
    """Low-discrepancy sample points shared by the samples of a pixel.

    Sample ``s`` of a pixel with ``spp`` samples takes, for its ``j``-th of
    ``per_sample`` estimates, point ``m = s * per_sample + j`` of its group's
    Kronecker sequence (``frac(m alpha)``, :data:`ALPHAS`), rotated by a
    per-pixel random shift (Cranley-Patterson): the ``spp * per_sample``
    points of a pixel are stratified in every dimension whatever their
    number, fill the joint space of the groups, and pixels are independent.
    Arithmetic is in 32-bit fixed point (exact modulo 1).
    """

    def __init__(self, lane: mi.UInt32, spp: int, seed):
        # (``spp`` enters the kernels as an input, not a literal, as does a
        # Python ``seed``: mi_splat.jit)
        self.pixel, self.sample = jit.Divisor(spp).divmod(lane)
        self.seed = _seed(seed)

    @staticmethod
    def continued(pixel: mi.UInt32, point: mi.UInt32, seed: int) -> 'PixelStrata':
        """Points ``point`` of the sequences of pixels ``pixel`` (one per
        lane, each the first of its lane's estimates): the same sequence a
        pixel's samples take, continued past them, so that points added to
        a pixel stay stratified with the ones it has (adaptive sampling)."""
        out = PixelStrata.__new__(PixelStrata)
        out.pixel, out.sample = mi.UInt32(pixel), mi.UInt32(point)
        out.seed = _seed(seed)
        return out

    def _shift(self, dim: int) -> mi.UInt32:
        return mi.sample_tea_32(self.pixel, self.seed ^ ((0x9E3779B9 * (dim + 1)) & 0xFFFFFFFF))[0]

    def point(self, j, per_sample: int, dim: int, size: int):
        """``size`` coordinates in [0, 1) of estimate ``j`` (of
        ``per_sample`` per image sample) in the group of dimensions ``dim``
        (as many as the group has: :data:`ALPHAS`)."""
        alphas = ALPHAS[dim]
        if size != len(alphas):
            raise ValueError(f'PixelStrata.point: group {dim} has {len(alphas)} coordinates, '
                             f'not {size}')
        if isinstance(per_sample, int) and per_sample != 1:
            per_sample = jit.one(mi.UInt32, per_sample)
        m = self.sample * per_sample + mi.UInt32(j)
        coords = []
        for a, alpha in enumerate(alphas):
            bits = m * alpha + self._shift(dim * 4 + a)          # wraps modulo 2^32
            coords.append(mi.Float(bits >> 8) * (1.0 / (1 << 24)))
        return coords


def _seed(seed) -> mi.UInt32:
    """A per-render seed as a kernel input."""
    if isinstance(seed, int):
        return jit.one(mi.UInt32, seed & 0xFFFFFFFF)
    return mi.UInt32(seed)
