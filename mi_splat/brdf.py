"""Glossy materials of a scene: which BSDFs get radiance records, at which
HSH order, and their cosine-weighted BRDF projected onto HSH.

For Eq. (9) the glossy lobe ``f(w_o, w) cos(theta)`` of each BSDF is
projected onto the HSH basis for every outgoing (view) direction ``w_o``.
An isotropic BSDF with constant parameters depends on ``w_o`` only through
``theta_o`` once ``w_o`` is turned to azimuth 0, where the lobe is even in
``phi``: only the cosine-type coefficients (m >= 0) are non-zero.  They are
tabulated over ``cos(theta_o)`` (``BINS`` nodes from 0 to 1, linear
interpolation), and
the azimuth of ``w_o`` enters at splat time as a z-rotation.  The table is
computed numerically through the BSDF's own ``eval`` with only its glossy
lobes enabled, so any Mitsuba BSDF with a glossy lobe works.

Order selection (``hsh_order='auto'``): by Parseval, an order-n projection
keeps the fraction ``sum c^2 / int rho^2`` of the lobe's energy; the order
is the smallest whose fraction, averaged over ``cos(theta_o)``, reaches
``CAPTURE`` (0.95).  A BSDF for which ``max_order`` does not reach it (a
near-mirror), an anisotropic one, one whose glossy parameters are textured,
or a purely specular (delta) one, is *traced*: its reflection of indirect
light is sampled by ray tracing per pixel instead of interpolated, so
nothing silently blurs a mirror.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from . import hsh, jit, soa

NONE = 0xFFFFFFFF   # material index of samples with no cached glossy lobe

BINS = 64           # cos(theta_o) bins of a BRDF table
CAPTURE = 0.95      # fraction of a lobe's energy an 'auto' order must keep
QUAD_THETA = 96     # quadrature over incident directions when tabulating
QUAD_PHI = 192

GLOSSY = mi.BSDFFlags.GlossyReflection
DELTA = mi.BSDFFlags.DeltaReflection
DIFFUSE_ANY = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
NOT_DIFFUSE = mi.BSDFFlags.All & ~mi.BSDFFlags.DiffuseReflection   # the lobes records do not serve
OTHER_LOBES = (mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection
               | mi.BSDFFlags.GlossyTransmission | mi.BSDFFlags.DeltaTransmission
               | mi.BSDFFlags.DiffuseTransmission | mi.BSDFFlags.Null)


def bsdf_id(bsdf) -> int:
    """Registry id of a BSDF, as ``dr.reinterpret_array(UInt32, si.bsdf())``
    gives it per sample."""
    return int(dr.reinterpret_array(mi.UInt32, mi.BSDFPtr(bsdf))[0])


def lobe_table(bsdf, order: int, bins: int = BINS, n_theta: int = QUAD_THETA,
               n_phi: int = QUAD_PHI):
    """Cosine-type HSH coefficients of the glossy lobe for ``bins`` view
    directions: array (bins, nq, 3), nq = order (order + 1) / 2 in the order
    of the index l (l + 1) / 2 + m, and the lobe's energy ``int rho^2`` per bin (bins, 3)."""
    # cos(theta_o) nodes from grazing to normal incidence: at mu = 1 the lobe
    # is symmetric about the normal and its m > 0 terms vanish, so the
    # ill-defined azimuth of a view along the normal does not matter
    mu = np.maximum(np.arange(bins) / (bins - 1), 1e-4)
    d, w = hsh.quadrature(n_theta, n_phi)
    nd = d.shape[0]
    wi = np.stack([np.sqrt(1 - mu * mu), np.zeros_like(mu), mu], -1)   # view direction
    si = dr.zeros(mi.SurfaceInteraction3f, bins * nd)
    si.wi = soa.from_numpy(mi.Vector3f, np.repeat(wi, nd, axis=0).T.astype(np.float32))
    si.uv = mi.Point2f(0.5)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.n = mi.Vector3f(0, 0, 1)
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, GLOSSY)
    wo = soa.from_numpy(mi.Vector3f, np.tile(d, (bins, 1)).T.astype(np.float32))
    f = np.array(mi.Color3f(bsdf.eval(ctx, si, wo))).T.reshape(bins, nd, 3).astype(np.float64)
    B = hsh.basis_np(order, d)                               # (nd, n^2)
    ls, ms = lm_cos(order)
    Bc = B[:, [hsh.index(l, m) for l, m in zip(ls, ms)]]
    coeffs = np.einsum('nq,bnc->bqc', Bc * w[:, None], f)
    energy = np.einsum('n,bnc->bc', w, f * f)
    return coeffs, energy


def lm_cos(order: int):
    """(l, m) of the cosine-type coefficients (m >= 0), in table order."""
    ls, ms = [], []
    for l in range(order):
        for m in range(l + 1):
            ls.append(l)
            ms.append(m)
    return np.array(ls), np.array(ms)


def captured(coeffs, energy, order: int) -> float:
    """Fraction of the lobe's energy kept at ``order`` (mean over bins and channels)."""
    keep = coeffs[:, :order * (order + 1) // 2]     # bands l < order come first
    # The sine-type coefficients vanish, the m > 0 cosine ones count once each
    e = np.sum(keep * keep, axis=1)
    ok = energy > 0
    return float(np.mean(e[ok] / energy[ok])) if np.any(ok) else 1.0


@dataclass
class Material:
    name: str
    id: int                 # BSDF registry id
    mode: str               # 'cached' or 'traced'
    order: int = 0          # HSH order used ('cached')
    captured: float = 0.0   # lobe energy fraction kept at that order
    reason: str = ''        # why it is traced
    table: np.ndarray | None = field(default=None, repr=False)   # (BINS, nq, 3)
    whole: bool = False     # traced whole, diffuse part too (no records at all)


def _textured_glossy(bsdf) -> bool:
    params = mi.traverse(bsdf)
    keys = [k for k in params.keys() if k.endswith('.data')]
    return any(not (k.startswith('diffuse_reflectance') or k.startswith('reflectance')
                    or k.startswith('base_color')) for k in keys)


def honours_lobe_mask(bsdf) -> bool:
    """Whether ``bsdf.eval`` restricts itself to the lobes a context enables
    (Mitsuba's ``principled`` and ``principledthin`` evaluate every lobe
    whatever the mask): the diffuse part of a BSDF is told from the rest
    through the mask, so a BSDF that ignores it cannot be cached."""
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(0.28, 0.0, 0.96)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.n = mi.Vector3f(0, 0, 1)
    si.uv = mi.Point2f(0.5)
    wo = mi.Vector3f(-0.6, 0.0, 0.8)
    values = []
    for lobes in (mi.BSDFFlags.DiffuseReflection, mi.BSDFFlags.All & ~DIFFUSE_ANY):
        ctx = mi.BSDFContext(mi.TransportMode.Radiance, lobes)
        values.append(np.array(mi.Color3f(bsdf.eval(ctx, si, wo))).ravel())
    full = np.array(mi.Color3f(bsdf.eval(mi.BSDFContext(), si, wo))).ravel()
    # each masked value is a part of the whole; an ignored mask gives the whole twice
    both = np.all(values[0] > 0) and np.all(values[1] > 0)
    return not (both and np.allclose(values[0], full, rtol=1e-4)
                and np.allclose(values[1], full, rtol=1e-4))


# BSDFs that perturb the shading normal at a texture's scale: the irradiance
# a record holds is for its own normal, and between records the normal
# changes faster than Eq. (2)'s normal term and the rotational gradient
# follow (a bump-mapped sphere under a sky: 4 x 4 blurred error 8.8x `path`'s
# at the same spp, a normal-mapped one 5.9x, with the mean right), so they are
# traced whole
NORMAL_PERTURBING = ('BumpMap', 'NormalMap')


def classify(bsdf, hsh_order, max_order: int) -> Material:
    """Decide how the non-diffuse lobes of ``bsdf`` are handled (see the
    module docstring): cached in radiance records, or traced."""
    flags = bsdf.flags()
    name = bsdf.id() or type(bsdf).__name__
    mid = bsdf_id(bsdf)
    if bsdf.class_name() in NORMAL_PERTURBING:
        return Material(name, mid, 'traced', whole=True,
                        reason=f'{bsdf.class_name()} perturbs the shading normal faster than '
                               'records can follow: traced whole')
    if not honours_lobe_mask(bsdf):
        return Material(name, mid, 'traced', whole=True,
                        reason=f'{bsdf.class_name()} ignores the lobe mask of its context: '
                               'its diffuse part cannot be told apart, so it is traced whole')
    if mi.has_flag(flags, mi.BSDFFlags.Transmission) or mi.has_flag(flags, mi.BSDFFlags.Null):
        return Material(name, mid, 'traced', reason='transmission: traced through')
    if not mi.has_flag(flags, GLOSSY):
        return Material(name, mid, 'traced', reason='specular (delta) reflection')
    if mi.has_flag(flags, mi.BSDFFlags.Anisotropic):
        return Material(name, mid, 'traced', reason='anisotropic')
    if _textured_glossy(bsdf):
        return Material(name, mid, 'traced', reason='textured glossy parameters')
    top = max_order if hsh_order == 'auto' else int(hsh_order)
    coeffs, energy = lobe_table(bsdf, top)
    if hsh_order != 'auto':
        return Material(name, mid, 'cached', top, captured(coeffs, energy, top), table=coeffs)
    for n in range(1, top + 1):
        frac = captured(coeffs, energy, n)
        if frac >= CAPTURE:
            nq = n * (n + 1) // 2
            return Material(name, mid, 'cached', n, frac, table=coeffs[:, :nq].copy())
    # (the loop's last fraction is that of order ``top``)
    return Material(name, mid, 'traced', top, frac,
                    reason=f'order {top} keeps {frac:.1%} of the lobe (< {CAPTURE:.0%})')


class GlossyMaterials:
    """The glossy BSDFs of a scene and the Dr.Jit tables the kernels read.

    ``lut[bsdf registry id]`` is the material index (``NONE`` for BSDFs with
    no cached glossy lobe); ``traced_lut[id]`` is true for traced ones;
    ``tables`` holds every cached material's table, padded to ``order``
    (the largest order, that of the radiance records), flattened as
    ``((material * BINS + bin) * nq + q) * 3 + channel``; ``orders`` the order
    of each material."""

    def __init__(self, materials: list):
        self.materials = materials
        self.cached = [m for m in materials if m.mode == 'cached']
        self.traced = [m for m in materials if m.mode == 'traced']
        self.order = max([m.order for m in self.cached], default=0)
        ids = [m.id for m in materials]
        size = max(ids, default=0) + 1
        lut = np.full(size, NONE, np.uint32)
        traced = np.zeros(size, bool)
        whole = np.zeros(size, bool)
        for i, m in enumerate(self.cached):
            lut[m.id] = i
        for m in self.traced:
            traced[m.id] = True
            whole[m.id] = m.whole
        self.lut = jit.host(mi.UInt32, lut)
        self.traced_lut = jit.host(mi.Bool, traced)
        self.whole_lut = jit.host(mi.Bool, whole)
        self.lut_size = size
        if self.cached:
            nq = self.order * (self.order + 1) // 2
            t = np.zeros((len(self.cached), BINS, nq, 3), np.float32)
            for i, m in enumerate(self.cached):
                t[i, :, :m.table.shape[1]] = m.table
            self.tables = jit.host(mi.Float, t)
            self.orders = jit.host(mi.UInt32, np.array([m.order for m in self.cached], np.uint32))
        else:
            self.tables, self.orders = mi.Float(0.0), mi.UInt32(0)
        self._tilt = {}

    def tilt_table(self, order: int):
        """The HSH tilt table of ``order`` (:class:`mi_splat.hsh.TiltTable`,
        built once per process) and its Dr.Jit arrays for the kernels: the
        flat table, the block structure (per block-order row: first column,
        column count) and the permutation from block order to index order."""
        if order not in self._tilt:
            t = hsh.tilt_table(order)
            n2 = hsh.count(order)
            lo = np.where(np.arange(n2) < t.n_cos, 0, t.n_cos).astype(np.uint32)
            width = np.where(np.arange(n2) < t.n_cos, t.n_cos, n2 - t.n_cos).astype(np.uint32)
            self._tilt[order] = (t, jit.host(mi.Float, t.table.astype(np.float32)),
                                 jit.host(mi.UInt32, lo), jit.host(mi.UInt32, width),
                                 jit.host(mi.UInt32, t.perm.astype(np.uint32)))
        return self._tilt[order]

    @staticmethod
    def of(scene: mi.Scene, hsh_order, max_order: int) -> 'GlossyMaterials':
        seen, materials = set(), []
        for shape in scene.shapes():
            bsdf = shape.bsdf()
            if bsdf is None:
                continue
            flags = bsdf.flags()
            if not flags & OTHER_LOBES and honours_lobe_mask(bsdf) and \
                    bsdf.class_name() not in NORMAL_PERTURBING:
                continue    # diffuse reflection only: irradiance records serve it all
            key = bsdf_id(bsdf)
            if key in seen:
                continue
            seen.add(key)
            materials.append(classify(bsdf, hsh_order, max_order))
        return GlossyMaterials(materials)

    def lookup(self, bsdf_ptr, active):
        """Per sample: material index (``NONE`` if none), whether its
        non-diffuse lobes are traced, and whether it is traced whole."""
        ids = dr.reinterpret_array(mi.UInt32, bsdf_ptr)
        ok = active & (ids < self.lut_size)
        mat = dr.gather(mi.UInt32, self.lut, ids, ok)
        traced = dr.gather(mi.Bool, self.traced_lut, ids, ok)
        whole = dr.gather(mi.Bool, self.whole_lut, ids, ok)
        return dr.select(ok, mat, NONE), ok & traced, ok & whole

    def summary(self) -> list:
        return [{'bsdf': m.name, 'mode': m.mode, 'order': m.order,
                 'captured': round(m.captured, 4), **({'reason': m.reason} if m.reason else {})}
                for m in self.materials]
