"""The cross-bilateral filter of the sampled emitters' diffuse direct light
(mi_splat.direct_filter): it averages within a surface and never across
one, it lowers a penumbra's error against a converged reference, and it
leaves what it does not serve (exact delta lights) bit for bit."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import splat_integrator
from test_lights import edge_scene, soft_shadow_scene

from mi_splat import direct_filter


def grid_inputs(E, depth, normal, rho=0.5, rays=8, noise=0.0, seed=1, spread=1.0):
    """Per-pixel sums of ``rays`` rays per pixel of an (H, W) image: light
    ``E`` (plus Gaussian noise of relative size ``noise`` per ray) times
    ``rho``, on a surface at ``depth`` (z) with ``normal``; ``spread``
    scales the rays' sum of squares (above 1: the rays seem to disagree
    where they do not, so that the noise test passes any neighbour)."""
    h, w = E.shape
    rng = np.random.default_rng(seed)
    Li = rho * E[..., None] * (1 + noise * rng.standard_normal((h, w, rays)))
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    p = rays * np.stack([xs * 0.01, ys * 0.01, depth], -1).reshape(-1, 3)
    n = rays * np.broadcast_to(np.asarray(normal, np.float32), (h * w, 3))
    f = lambda a: mi.Float(np.ascontiguousarray(np.ravel(a), np.float32))   # noqa: E731
    return (w, h, mi.Color3f(*[f(Li.sum(-1))] * 3), mi.Color3f(*[f(np.full(h * w, rays * rho))] * 3),
            mi.Point3f(*[f(p[:, i]) for i in range(3)]), mi.Vector3f(*[f(n[:, i]) for i in range(3)]),
            f(np.full(h * w, rays)), f(spread * (Li ** 2).sum(-1)))


def filtered(args, radius=3):
    """The filtered light per pixel over its albedo sum: the pixels' E."""
    out = direct_filter.filter_direct(*args, radius)
    return np.array(out[0]).reshape(args[1], args[0]) / np.array(args[3][0]).reshape(args[1], args[0])


def test_noise_on_a_plane_falls_and_the_mean_stays():
    args = grid_inputs(np.ones((40, 40)), np.zeros((40, 40)), (0, 0, 1), noise=0.8)
    E = np.array(args[2][0]).reshape(40, 40) / np.array(args[3][0]).reshape(40, 40)
    F = filtered(args)
    # (a separable Gaussian of sigma 2 pixels: the variance falls by up to
    # 1/(4 pi sigma^2) ~ 25x; the noise test keeps some of it)
    assert F[5:-5, 5:-5].var() < E.var() / 8
    assert abs(F.mean() - E.mean()) < 0.01


def test_it_never_mixes_two_surfaces():
    """A step (two parallel planes at different depths, as a box's top over
    the floor) and a crease (two normals): each side keeps its own light."""
    E = np.where(np.arange(40)[None, :] < 20, 1.0, 3.0) * np.ones((40, 1))
    step = np.where(np.arange(40)[None, :] < 20, 0.0, 0.5) * np.ones((40, 1))
    # (noise-free light whose rays seem to disagree: only the surface test
    # keeps the sides apart; on one plane they mix)
    F = filtered(grid_inputs(E.astype(np.float32), step, (0, 0, 1), spread=20))
    assert np.allclose(F, E, rtol=1e-5)
    mixed = filtered(grid_inputs(E.astype(np.float32), np.zeros((40, 40)), (0, 0, 1), spread=20))
    assert mixed[:, 19].min() > 1.2 and mixed[:, 20].max() < 2.8
    # a crease: the same plane of positions, but normals apart (a tent's two sides)
    args = list(grid_inputs(E.astype(np.float32), np.zeros((40, 40)), (0, 0, 1), spread=20))
    nx = np.where(np.arange(40)[None, :] < 20, 0.6, -0.6) * np.ones((40, 1))
    args[5] = mi.Vector3f(mi.Float(8 * nx.ravel().astype(np.float32)), 0.0, 6.4)
    assert np.allclose(filtered(args), E, rtol=1e-5)


def test_light_that_changes_more_than_its_noise_is_kept():
    """A noise-free gradient (a falloff the rays agree on): nothing to
    average away, so nothing moves, even at the image's border."""
    E = np.linspace(0.2, 2.0, 40)[None, :] * np.ones((40, 1))
    assert np.allclose(filtered(grid_inputs(E, np.zeros((40, 40)), (0, 0, 1))), E, rtol=1e-4)


@pytest.mark.parametrize('rfilter', ['box', 'gaussian'])
def test_penumbra_error_falls_against_a_converged_reference(rfilter):
    """A soft shadow on a floor (direct light only): with the filter its
    error against Mitsuba's `direct` converged is well below the unfiltered
    render's at the same samples, and the image as bright, with a box
    filter (a pixel's rays summed) and with a Gaussian (each ray
    carries an equal share of its pixel's filtered light, developed at its
    own position)."""
    scene = soft_shadow_scene(rfilter=rfilter)
    ref = np.array(mi.render(scene, integrator=mi.load_dict(
        {'type': 'direct', 'emitter_samples': 16, 'bsdf_samples': 16}), spp=2048, seed=9))
    err = {}
    for r in (0, 3):
        img = np.array(mi.render(scene, integrator=splat_integrator(
            max_depth=2, direct_refine=0, direct_supersampling=1, direct_filter=r),
            spp=4, seed=3))
        assert abs(img.mean() / ref.mean() - 1) < 0.02
        err[r] = np.mean((img - ref) ** 2)
    assert err[3] < 0.2 * err[0]


def test_exact_lights_are_left_alone():
    """Spot and point lights are exact: nothing to filter, the same image
    (to the rounding of the pixels' atomic sums, whose order varies)."""
    scene = edge_scene()
    a, b = [np.array(mi.render(scene, integrator=splat_integrator(
        max_depth=2, direct_filter=r), spp=4, seed=2)) for r in (0, 3)]
    assert np.allclose(a, b, rtol=1e-5, atol=1e-7)
