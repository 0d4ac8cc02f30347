"""Gathering records at arbitrary points equals a brute-force float64 NumPy
evaluation of Eqs. (1)-(3) and (8) over every (point, record) pair."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, sector_mask, splat_integrator
from mi_splat.gather import RecordGrid, gather
from mi_splat.splat import BEHIND_TOLERANCE, W_MAX, Weighting


def brute_force(rec, p, n, a, smooth=False, kappa=1.0):
    d = p[:, None, :] - rec['p'][None]                       # (P, K, 3)
    dist = np.linalg.norm(d, axis=-1)
    err = dist / rec['R'][None] + np.linalg.norm(n[:, None] - rec['n'][None], axis=-1) \
        * np.sqrt(0.5) * kappa
    w = 1.0 / np.maximum(err, 1.0 / W_MAX)
    front = np.einsum('pkc,pkc->pk', d, 0.5 * (n[:, None] + rec['n'][None])) \
        < -BEHIND_TOLERANCE * a * rec['R'][None]
    ok = (w >= 1.0 / a) & ~front & sector_mask(d, rec)
    cross = np.cross(rec['n'][None], n[:, None])             # n_k x n
    E = rec['E'][None] + np.einsum('kcj,pkj->pkc', rec['grad_r'], cross) \
        + np.einsum('kcj,pkj->pkc', rec['grad_t'], d)
    E = np.maximum(E, 0.0)
    wa = (w - 1.0 / a) if smooth else w
    sw = np.sum(np.where(ok, wa, 0.0), axis=1)
    sE = np.sum(np.where(ok[..., None], wa[..., None] * E, 0.0), axis=1)
    return np.where(sw[:, None] > 0, sE / np.where(sw > 0, sw, 1.0)[:, None], 0.0), sw


@pytest.mark.parametrize('a, smooth, kappa, sectors', [
    (0.15, False, 1.0, 0.0), (0.4, True, 1.0, 0.0), (0.15, False, 0.25, 0.0),
    (0.15, False, 0.25, 1.0)])
def test_gather_equals_bruteforce(a, smooth, kappa, sectors):
    scene = cornell(48)
    integ = splat_integrator(accuracy=a, hemisphere_samples=64, sector_bound=sectors)
    mi.render(scene, integrator=integ, spp=1)
    records = integ.cache.records
    rec = {k: v.astype(np.float64) for k, v in records.to_numpy().items()}
    # points on and near the records' surfaces, with their normals
    rng = np.random.default_rng(3)
    idx = rng.integers(0, len(records), 1000)
    p = rec['p'][idx] + rng.normal(0, 0.05, (1000, 3))
    n = rec['n'][idx] + rng.normal(0, 0.1, (1000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    grid = RecordGrid.build(records, a)
    assert grid.levels >= 2                                  # radii span octaves
    E, w = gather(records, grid, Weighting(a, smooth, kappa),
                  mi.Point3f(p.T.astype(np.float32)), mi.Vector3f(n.T.astype(np.float32)))
    E, w = np.array(E).T, np.array(w)
    E_ref, w_ref = brute_force(rec, p, n, a, smooth, kappa)
    reached = w_ref > 0
    assert 0.1 < reached.mean() < 1.0                         # some points reach none
    np.testing.assert_allclose(w, w_ref, rtol=1e-3, atol=1e-3 * w_ref.max())
    np.testing.assert_allclose(E[reached], E_ref[reached], rtol=1e-3,
                               atol=1e-4 * E_ref.max())
    assert np.all(E[~reached] == 0)


def test_empty_grid():
    assert RecordGrid.build(None, 0.1) is None
    E, w = gather(None, None, Weighting(0.1), mi.Point3f(0, 0, 0), mi.Vector3f(0, 0, 1))
    assert float(w[0]) == 0 and float(E[0][0]) == 0


def mirror_sphere_renders(option, values):
    """The mirror sphere of tests/test_materials.py at max_depth 6, rendered
    with ``option`` at each of ``values``: each render's sphere matches
    `path` in the mean (within 2%); returns {value: (relMSE, records)}."""
    import test_materials as tm
    scene = tm.sphere_scene({'type': 'conductor'})
    mask = tm.sphere_pixels(scene)
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 6}),
                             spp=2048, seed=2))
    out = {}
    for value in values:
        integ = splat_integrator(max_depth=6, accuracy=0.1, **{option: value})
        img = np.array(mi.render(scene, integrator=integ, spp=16, seed=1))
        assert img[mask].mean() == pytest.approx(ref[mask].mean(), rel=0.02), (option, value)
        out[value] = (np.mean((img[mask] - ref[mask]) ** 2 / (ref[mask] ** 2 + 0.01)),
                      integ.stats['records'])
    return out


def test_chain_gather_serves_the_far_side_of_a_mirror():
    """With max_depth > 3, a mirror's reflection of the records-covered
    scene takes its indirect light from a gather: the same mean as
    tracing `path` on, with less noise (measured: relMSE 1.8e-3 against
    1.2e-2 on the mirror sphere of tests/test_materials.py)."""
    out = mirror_sphere_renders('chain_gather', (True, False))
    assert out[True][0] < 0.5 * out[False][0], out
