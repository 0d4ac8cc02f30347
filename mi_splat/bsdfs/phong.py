r"""The ``phong`` BSDF: energy-normalised modified Phong (Lafortune and
Willems 1994), the material of the paper's glossy scenes.

.. math::

    f(\omega_i, \omega_o) = \frac{k_d}{\pi}
        + k_s \frac{e + 2}{2 \pi} \max(0, \omega_o \cdot r(\omega_i))^e

with ``r`` the mirror direction of ``wi`` about the normal.  The
normalisation makes the specular albedo at normal incidence at most ``k_s``
(less where the lobe dips below the horizon), so ``k_d + k_s <= 1`` is energy
conserving.  One lobe is chosen with probability proportional to the mean of
its reflectance; the diffuse lobe is sampled by its cosine and the specular
lobe by ``cos^e`` around the mirror direction (pdf ``(e + 1) / (2 pi)
cos^e``), rejecting directions below the surface.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

PLUGIN_NAME = 'phong'
VARIANT = mi.variant()   # the variant this module's class was defined for


def _reflectance(props, name, default):
    """A constant or textured reflectance; returns (texture, mean, max) with
    mean/max of a constant (None for textures)."""
    if name in props:
        value = props.get(name)
        if isinstance(value, (int, float)):
            value = mi.ScalarColor3f(float(value))
        if isinstance(value, mi.Texture):
            return value, None, None
        c = mi.ScalarColor3f(value)
    else:
        c = mi.ScalarColor3f(default)
    if min(c) < 0:
        raise ValueError(f"phong: '{name}' must be non-negative, got {list(c)}")
    tex = mi.load_dict({'type': 'rgb', 'value': [float(v) for v in c]})
    return tex, sum(c) / 3.0, c


class PhongBSDF(mi.BSDF):
    r"""
    .. pluginparameters::

     * - diffuse_reflectance
       - |spectrum| or |texture|
       - k_d (Default: 0.5)
     * - specular_reflectance
       - |spectrum|
       - k_s, constant (Default: 0.2)
     * - exponent
       - |float|
       - Phong exponent e >= 0 (Default: 20)

    Constant reflectances must satisfy k_d + k_s <= 1 in every channel.
    """

    def __init__(self, props):
        super().__init__(props)
        self.kd, kd_mean, kd = _reflectance(props, 'diffuse_reflectance', 0.5)
        self.ks, ks_mean, ks = _reflectance(props, 'specular_reflectance', 0.2)
        if ks_mean is None:
            raise ValueError("phong: 'specular_reflectance' must be a constant colour")
        e = props.get('exponent', 20.0)
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not (e >= 0) \
                or e != e or e == float('inf'):
            raise ValueError(f"phong: 'exponent' must be a finite number >= 0, got {e!r}")
        self.exponent = float(e)
        if kd is not None and max(kd[c] + ks[c] for c in range(3)) > 1.0 + 1e-6:
            raise ValueError('phong: diffuse_reflectance + specular_reflectance exceeds 1 '
                             '(the BSDF would create energy)')
        self.ks_value = mi.ScalarColor3f(ks)
        # Probability of sampling the specular lobe
        d = kd_mean if kd_mean is not None else 0.5
        total = d + ks_mean
        self.p_spec = float(ks_mean / total) if total > 0 else 0.0
        reflection = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection \
            | mi.BSDFFlags.FrontSide
        self.m_components = [mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide,
                             mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide]
        self.m_flags = reflection

    # ---------------------------------------------------------------- lobes
    def _lobes(self, ctx):
        """Which lobes the context asks for (component index or type mask)."""
        diffuse = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0)
        glossy = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1)
        return diffuse, glossy

    def _spec_lobe(self, wi, wo):
        r = mi.Vector3f(-wi.x, -wi.y, wi.z)
        return dr.power(dr.maximum(dr.dot(r, wo), 0.0), self.exponent)

    def _pdf(self, ctx, wi, wo, diffuse, glossy):
        p_spec = self.p_spec if diffuse else 1.0
        p_spec = p_spec if glossy else 0.0
        pd = dr.maximum(wo.z, 0.0) * dr.inv_pi
        ps = (self.exponent + 1.0) * dr.inv_two_pi * self._spec_lobe(wi, wo)
        return (1.0 - p_spec) * pd + p_spec * ps

    # ---------------------------------------------------------------- BSDF API
    def eval(self, ctx, si, wo, active=True):
        diffuse, glossy = self._lobes(ctx)
        wi = si.wi
        ok = active & (wi.z > 0) & (wo.z > 0)
        f = mi.Color3f(0.0)
        if diffuse:
            f += self.kd.eval(si, ok) * dr.inv_pi
        if glossy:
            f += mi.Color3f(self.ks_value) * ((self.exponent + 2.0) * dr.inv_two_pi
                                              * self._spec_lobe(wi, wo))
        return dr.select(ok, f * wo.z, 0.0)

    def pdf(self, ctx, si, wo, active=True):
        diffuse, glossy = self._lobes(ctx)
        if not (diffuse or glossy):
            return mi.Float(0.0)
        ok = active & (si.wi.z > 0) & (wo.z > 0)
        return dr.select(ok, self._pdf(ctx, si.wi, wo, diffuse, glossy), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        diffuse, glossy = self._lobes(ctx)
        bs = dr.zeros(mi.BSDFSample3f)
        if not (diffuse or glossy):
            return bs, mi.Color3f(0.0)
        wi = si.wi
        active = active & (wi.z > 0)
        p_spec = (self.p_spec if diffuse else 1.0) if glossy else 0.0
        choose_spec = sample1 < p_spec
        # Diffuse: cosine-weighted hemisphere
        wo_d = mi.warp.square_to_cosine_hemisphere(sample2)
        # Specular: cos^e lobe around the mirror direction
        cos_a = dr.power(sample2.x, 1.0 / (self.exponent + 1.0))
        sin_a = dr.safe_sqrt(1.0 - cos_a * cos_a)
        s, c = dr.sincos(dr.two_pi * sample2.y)
        r = mi.Vector3f(-wi.x, -wi.y, wi.z)
        wo_s = mi.Frame3f(r).to_world(mi.Vector3f(sin_a * c, sin_a * s, cos_a))
        wo = dr.select(choose_spec, wo_s, wo_d)
        active &= wo.z > 0
        bs.wo = wo
        bs.eta = 1.0
        bs.sampled_component = dr.select(choose_spec, 1, 0)
        bs.sampled_type = dr.select(choose_spec, int(mi.BSDFFlags.GlossyReflection),
                                    int(mi.BSDFFlags.DiffuseReflection))
        bs.pdf = dr.select(active, self._pdf(ctx, wi, wo, diffuse, glossy), 0.0)
        f = self.eval(ctx, si, wo, active)
        weight = dr.select(active & (bs.pdf > 0), f / bs.pdf, 0.0)
        return bs, weight

    def eval_diffuse_reflectance(self, si, active=True):
        return self.kd.eval(si, active)

    def traverse(self, callback):
        callback.put('exponent', self.exponent, mi.ParamFlags.NonDifferentiable)

    def to_string(self):
        return (f'PhongBSDF[exponent={self.exponent}, specular_reflectance='
                f'{list(self.ks_value)}]')
