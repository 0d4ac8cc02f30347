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

# Fixed-point multipliers of the R_d sequences (Roberts 2018): the inverse
# powers of the generalised golden ratio phi_d (x^(d+1) = x + 1), times 2^32
_R2 = (3242174889, 2447445414)                  # phi_2 = 1.324717957...
_R3 = (3518319155, 2882110345, 2360945575)      # phi_3 = 1.220744084...


class PixelStrata:
    """Low-discrepancy sample points shared by the samples of a pixel.

    Sample ``s`` of a pixel with ``spp`` samples takes, for its ``j``-th of
    ``per_sample`` estimates, point ``m = s * per_sample + j`` of an R_d
    sequence (``frac(m alpha)``), rotated by a per-pixel random shift
    (Cranley-Patterson): the ``spp * per_sample`` points of a pixel are
    stratified in every dimension whatever their number, and pixels are
    independent.  Arithmetic is in 32-bit fixed point (exact modulo 1).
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
        """``size`` (2 or 3) coordinates in [0, 1) of estimate ``j`` (of
        ``per_sample`` per image sample) in the group of dimensions ``dim``."""
        if isinstance(per_sample, int) and per_sample != 1:
            per_sample = jit.one(mi.UInt32, per_sample)
        m = self.sample * per_sample + mi.UInt32(j)
        alphas = _R2 if size == 2 else _R3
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
