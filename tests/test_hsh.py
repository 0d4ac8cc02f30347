"""Hemispherical harmonics: orthonormality, projection, rotation, the BRDF
projection, and the Dr.Jit evaluation of the basis."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mi_splat import brdf, hsh


def frame(n):
    """An orthonormal frame (rows s, t, n) with normal ``n``, from Mitsuba."""
    f = mi.Frame3f(mi.Vector3f(*[float(v) for v in n / np.linalg.norm(n)]))
    return np.array([np.array(f.s).ravel(), np.array(f.t).ravel(), np.array(f.n).ravel()])


def lobe(axis, sharpness):
    """A smooth positive lobe around ``axis`` (local coordinates)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return lambda d: np.exp(sharpness * (d @ axis - 1.0))


def test_orthonormal():
    """int_H H_i H_j = delta_ij, by Gauss-Legendre quadrature (order 10)."""
    d, w = hsh.quadrature(48, 96)
    B = hsh.basis_np(10, d)
    G = (B * w[:, None]).T @ B
    assert np.abs(G - np.eye(100)).max() < 1e-10


def test_projection_reconstruction():
    """Functions in the span are recovered exactly; a smooth lobe converges
    with the order (< 1% relative L2 error at order 10)."""
    rng = np.random.default_rng(0)
    c = rng.normal(size=36)
    back = hsh.project(lambda d: hsh.evaluate(c, d), 6)
    np.testing.assert_allclose(back, c, atol=1e-10)

    f = lobe([0.3, 0.2, 0.9], 8.0)
    d, w = hsh.quadrature(96, 192)
    errors = []
    for order in (2, 4, 6, 8, 10):
        rec = hsh.evaluate(hsh.project(f, order), d)
        errors.append(math.sqrt(np.sum(w * (rec - f(d)) ** 2) / np.sum(w * f(d) ** 2)))
    assert all(b < a for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 0.01


def test_basis_drjit_matches_numpy():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(500, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    phi = np.arctan2(d[:, 1], d[:, 0])
    values = hsh.basis(10, mi.Float(d[:, 2]), mi.Float(np.cos(phi)), mi.Float(np.sin(phi)),
                       sqrt=dr.sqrt)
    jit = np.stack([np.array(v) for v in values], -1)
    np.testing.assert_allclose(jit, hsh.basis_np(10, d), atol=2e-4)


def test_rotate_z_exact():
    """Rotation about the normal: rotate then evaluate = evaluate at the
    rotated directions, to rounding."""
    rng = np.random.default_rng(2)
    c = rng.normal(size=64)
    alpha = 0.7
    d, _ = hsh.quadrature(12, 24)
    rz = np.array([[math.cos(alpha), -math.sin(alpha), 0], [math.sin(alpha), math.cos(alpha), 0],
                   [0, 0, 1]])
    np.testing.assert_allclose(hsh.evaluate(hsh.rotate_z(c, alpha), d),
                               hsh.evaluate(c, d @ rz.T), atol=1e-10)


@pytest.mark.parametrize('normal', [[0.2, 0.1, 1.0], [-0.5, 0.3, 0.8], [0.0, 0.9, 0.5]])
def test_rotate_equals_reprojection(normal):
    """The ZYZ rotation with the Galerkin tilt equals a brute-force
    projection of the rotated function (fine grid), and the tabulated tilt
    matrix agrees with the computed one."""
    rng = np.random.default_rng(3)
    c = rng.normal(size=49)
    f_from, f_to = frame(np.array([0.1, -0.2, 1.0])), frame(np.array(normal))
    fast = hsh.rotate(c, f_from, f_to)
    ref = hsh.rotate_reference(c, f_from, f_to, n_theta=400, n_phi=800)
    assert np.abs(fast - ref).max() < 3e-3 * np.abs(ref).max()
    table = hsh.TiltTable(7)
    tabulated = hsh.rotate(c, f_from, f_to, tilt=table)
    assert np.abs(tabulated - fast).max() < 5e-3 * np.abs(fast).max()


def test_rotate_then_evaluate():
    """A lobe inside both hemispheres: its rotated coefficients evaluate to the
    lobe at the rotated directions (order 10, 15 degree tilt)."""
    f_from = frame(np.array([0.0, 0.0, 1.0]))
    f_to = frame(np.array([math.sin(math.radians(15)), 0.0, math.cos(math.radians(15))]))
    axis_world = np.array([0.3, 0.1, 1.0]) / np.linalg.norm([0.3, 0.1, 1.0])
    f = lobe(f_from @ axis_world, 10.0)
    rotated = hsh.rotate(hsh.project(f, 10), f_from, f_to)
    d, w = hsh.quadrature(64, 128)
    expected = lobe(f_to @ axis_world, 10.0)(d)
    err = math.sqrt(np.sum(w * (hsh.evaluate(rotated, d) - expected) ** 2)
                    / np.sum(w * expected ** 2))
    assert err < 0.02


@pytest.mark.parametrize('bsdf', [
    {'type': 'phong', 'exponent': 20.0, 'specular_reflectance': 0.5, 'diffuse_reflectance': 0.3},
    {'type': 'roughconductor', 'alpha': 0.3}])
def test_brdf_projection_matches_integral(bsdf):
    """Eq. (9) with the tabulated BRDF coefficients equals a direct numerical
    integral of L_i f cos over the hemisphere, for incoming radiance in the
    span of the basis."""
    b = mi.load_dict(bsdf)
    order = 8
    table, _ = brdf.lobe_table(b, order)
    rng = np.random.default_rng(4)
    lam = hsh.project(lobe([0.4, -0.1, 0.9], 3.0), order) + 0.1 * rng.normal(size=order ** 2)
    ls, ms = brdf.lm_cos(order)
    for bin_ in (5, 30, 60):
        mu = bin_ / (brdf.BINS - 1)
        phi_o = 0.9
        wi = np.array([math.sqrt(1 - mu * mu) * math.cos(phi_o),
                       math.sqrt(1 - mu * mu) * math.sin(phi_o), mu])
        # Eq. (9): cosine-type table coefficients turned to the view azimuth
        Lo = 0.0
        for q, (l, m) in enumerate(zip(ls, ms)):
            c = table[bin_, q, 0]
            Lo += c * (lam[hsh.index(l, 0)] if m == 0 else
                       math.cos(m * phi_o) * lam[hsh.index(l, m)]
                       + math.sin(m * phi_o) * lam[hsh.index(l, -m)])
        # Direct integral on an independent, finer grid
        d, w = hsh.quadrature(200, 400)
        si = dr.zeros(mi.SurfaceInteraction3f, len(w))
        si.wi = mi.Vector3f(*[float(v) for v in wi])
        si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
        ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.GlossyReflection)
        f = np.array(b.eval(ctx, si, mi.Vector3f(d.T.astype(np.float32))))[0]
        direct = float(np.sum(w * f * hsh.evaluate(lam, d)))
        assert Lo == pytest.approx(direct, rel=0.01, abs=1e-4)


def test_auto_order_follows_glossiness():
    """Sharper lobes need higher orders; a near-mirror is traced."""
    orders = []
    for e in (5.0, 20.0, 40.0):
        m = brdf.classify(mi.load_dict({'type': 'phong', 'exponent': e}), 'auto', 10)
        assert m.mode == 'cached' and m.captured >= brdf.CAPTURE
        orders.append(m.order)
    assert orders[0] < orders[1] < orders[2]
    mirror = brdf.classify(mi.load_dict({'type': 'phong', 'exponent': 5000.0}), 'auto', 10)
    assert mirror.mode == 'traced' and 'keeps' in mirror.reason
    forced = brdf.classify(mi.load_dict({'type': 'phong', 'exponent': 5000.0}), 4, 10)
    assert forced.mode == 'cached' and forced.order == 4
