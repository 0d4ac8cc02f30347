"""Splatting (Algorithm 1) equals a brute-force gather of Eq. (1)."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, sector_mask, splat_integrator
from mi_splat import gbuffer, splat
from mi_splat.gbuffer import SampleGrid
from mi_splat.records import RecordCache


def centre_gbuffer(scene, sensor=None):
    """The G-buffer at pixel centres (as integrator.splat builds it), in NumPy."""
    sensor = sensor or scene.sensors()[0]
    grid = SampleGrid.centres(sensor.film())
    gb = gbuffer.build(scene, sensor, None, grid, centered=True).to_numpy()
    return gb, (grid.height, grid.width)


def gather_numpy(gb, rec, a, smooth=False, kappa=1.0):
    """Eq. (1) at every pixel by looping over nothing but NumPy broadcasting:
    every record against every G-buffer point, no bounding boxes.  With
    ``smooth`` the accumulated weight is w - 1/a; ``kappa`` weighs the
    normal term of Eq. (2)."""
    p, n = gb['p'][:, None, :].astype(np.float64), gb['n'][:, None, :].astype(np.float64)
    pk, nk = rec['p'][None].astype(np.float64), rec['n'][None].astype(np.float64)
    Rk = rec['R'][None].astype(np.float64)
    d = p - pk
    # sqrt(1 - n . n_k) written as |n - n_k| / sqrt(2), exact for unit normals
    err = np.linalg.norm(d, axis=-1) / Rk + kappa * np.linalg.norm(n - nk, axis=-1) / np.sqrt(2)
    w = 1.0 / np.maximum(err, 1.0 / splat.W_MAX)                              # Eq. (2)
    front = np.sum(d * 0.5 * (n + nk), -1) < -splat.BEHIND_TOLERANCE * a * Rk
    ok = (w >= 1.0 / a) & ~front & gb['valid'][:, None]                       # Eq. (3)
    ok &= sector_mask(d, rec)
    cross = np.cross(nk, n)
    E = rec['E'][None] + np.einsum('kcj,ikj->ikc', rec['grad_r'], cross) \
        + np.einsum('kcj,ikj->ikc', rec['grad_t'], d)                       # Eq. (8)
    E = np.maximum(E, 0)
    w = np.where(ok, w - 1.0 / a if smooth else w, 0.0)
    sw = w.sum(1)
    sE = np.einsum('ik,ikc->ic', w, E)
    return np.where(sw[:, None] > 0, sE / np.maximum(sw, 1e-30)[:, None], 0.0), sw


@pytest.mark.parametrize('weighting, kappa, sectors', [
    ('smooth', 1.0, 0.0), ('paper', 1.0, 0.0), ('paper', 0.25, 0.0), ('paper', 0.25, 1.0)])
def test_splat_equals_gather(cornell_small, weighting, kappa, sectors):
    a = 0.2
    integ = splat_integrator(accuracy=a, hemisphere_samples=64, max_radius=12,
                             weighting=weighting, normal_weight=kappa, sector_bound=sectors)
    mi.render(cornell_small, integrator=integ, spp=2)
    assert len(integ.cache) > 50
    img = np.array(integ.splat(integ.cache, cornell_small))
    gb, (h, w) = centre_gbuffer(cornell_small)
    ref, sw = gather_numpy(gb, integ.cache.to_numpy(), a, weighting == 'smooth', kappa)
    ref = ref.reshape(h, w, 3)
    assert img.shape == (h, w, 3)
    covered = sw.reshape(h, w) > 0
    assert covered.mean() > 0.9          # the records reach most of the image
    scale = np.maximum(np.abs(ref), 1e-3 * np.abs(ref).max())
    assert np.max(np.abs(img - ref) / scale) < 1e-4
    assert np.all(img[~covered] == 0)
    if sectors:                          # the reaches cut pairs that pass Eq. (3)
        rec = integ.cache.to_numpy()
        assert np.isfinite(rec['near']).mean() > 0.3
        _, sw_all = gather_numpy(gb, {k: v for k, v in rec.items() if k != 'near'}, a,
                                 weighting == 'smooth', kappa)
        assert np.mean(sw < 0.999 * sw_all) > 0.02


def test_record_outside_weight_bound_contributes_nothing(cornell_small):
    """One record: exactly E' inside w >= 1/a, exactly zero outside (a splat
    whose weight test were dead code would fill its whole box)."""
    a = 0.3
    integ = splat_integrator(accuracy=a, hemisphere_samples=64)
    mi.render(cornell_small, integrator=integ, spp=1)
    rec = integ.cache.to_numpy()
    big = int(np.argmax(rec['R']))
    one = {k: v[big:big + 1] for k, v in rec.items()}
    img = np.array(integ.splat(RecordCache.from_numpy(one), cornell_small)).reshape(-1, 3)
    gb, _ = centre_gbuffer(cornell_small)
    ref, sw = gather_numpy(gb, one, a)
    inside = sw > 0
    assert 0 < inside.sum() < inside.size
    assert np.all(img[~inside] == 0)
    np.testing.assert_allclose(img[inside], ref[inside], rtol=1e-4, atol=1e-6)


def cornell_sensor(**film):
    """The Cornell box camera with the given film settings."""
    return mi.load_dict({
        'type': 'perspective', 'fov': 39.3077, 'fov_axis': 'smaller',
        'to_world': mi.ScalarTransform4f().look_at(origin=[0, 0, 3.9], target=[0, 0, 0],
                                                   up=[0, 1, 0]),
        'film': {'type': 'hdrfilm', 'rfilter': {'type': 'box'}, **film}})


def test_crop_window_matches_full_image():
    """A crop window splats exactly the corresponding part of the full image,
    and the render has the crop's size."""
    scene = cornell(40)
    full = cornell_sensor(width=40, height=40)
    crop = cornell_sensor(width=40, height=40, crop_offset_x=8, crop_offset_y=5,
                          crop_width=24, crop_height=20)
    integ = splat_integrator(accuracy=0.3, hemisphere_samples=64)
    mi.render(scene, integrator=integ, sensor=full, spp=1)
    ref = np.array(integ.splat(integ.cache, scene, full))
    img = np.array(integ.splat(integ.cache, scene, crop))
    assert img.shape == (20, 24, 3)
    # Compare where both cameras hit the same point: a pixel centre aimed
    # exactly at the crack between two walls may slip through in one of them
    (gb_full, _), (gb_crop, _) = centre_gbuffer(scene, full), centre_gbuffer(scene, crop)
    p_full = gb_full['p'].reshape(40, 40, 3)[5:25, 8:32]
    p_crop = gb_crop['p'].reshape(20, 24, 3)
    same = np.linalg.norm(p_full - p_crop, axis=-1) < 1e-4
    assert same.mean() > 0.99
    np.testing.assert_allclose(img[same], ref[5:25, 8:32][same], rtol=1e-4, atol=1e-6)
    out = mi.render(scene, integrator=integ, sensor=crop, spp=1)
    assert out.shape == (20, 24, 3)


def test_thin_lens_splats_within_the_circle_of_confusion(monkeypatch):
    """A thin lens's record boxes are the pinhole boxes widened by the
    largest circle of confusion: the same image as splatting every record
    over the whole film, from fewer (record, sample) pairs."""
    import mi_splat.splat as splat_module
    d = mi.cornell_box()
    d['sensor'] = {'type': 'thinlens', 'aperture_radius': 0.01, 'focus_distance': 4.5,
                   'fov': 39.3, 'to_world': d['sensor']['to_world'],
                   'film': {'type': 'hdrfilm', 'width': 64, 'height': 64,
                            'rfilter': {'type': 'box'}}}
    scene = mi.load_dict(d)
    out = {}
    for mode in ('bound', 'whole'):
        if mode == 'whole':
            monkeypatch.setattr(splat_module, '_circle_of_confusion', lambda *a: None)
        integ = splat_integrator(hemisphere_samples=64)
        img = np.array(mi.render(scene, integrator=integ, spp=4, seed=1))
        out[mode] = img, integ.stats['splat_pairs']
    np.testing.assert_allclose(out['bound'][0], out['whole'][0], rtol=1e-4, atol=1e-6)
    # (measured: 12% fewer; the tiles' culling already drops most of the rest)
    assert out["bound"][1] < 0.95 * out["whole"][1], (out["bound"][1], out["whole"][1])
