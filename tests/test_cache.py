"""Records persist across renders, can be dropped, saved and loaded."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, splat_integrator
from mi_splat import RecordCache
from mi_splat.records import SECTORS


def moved_sensor(x):
    return mi.load_dict({
        'type': 'perspective', 'fov': 39.3077, 'fov_axis': 'smaller',
        'to_world': mi.ScalarTransform4f().look_at(origin=[x, 0, 3.9], target=[0, 0, 0],
                                                   up=[0, 1, 0]),
        'film': {'type': 'hdrfilm', 'width': 40, 'height': 40, 'rfilter': {'type': 'box'}}})


def test_records_persist_and_are_reused_from_a_new_viewpoint():
    scene = cornell(40)
    integ = splat_integrator(hemisphere_samples=32, accuracy=0.2)
    mi.render(scene, integrator=integ, spp=1, seed=0)
    first = integ.stats['records']
    assert integ.stats['new_records'] == first > 0
    mi.render(scene, integrator=integ, spp=1, seed=0)       # same samples: nothing new
    assert integ.stats['new_records'] == 0 and integ.stats['records'] == first
    mi.render(scene, integrator=integ, sensor=moved_sensor(0.4), spp=1)
    reused = integ.stats['new_records']
    fresh = splat_integrator(hemisphere_samples=32, accuracy=0.2)
    mi.render(scene, integrator=fresh, sensor=moved_sensor(0.4), spp=1)
    assert 0 < reused < 0.5 * fresh.stats['new_records']
    assert integ.stats['records'] == first + reused


def test_clear_cache_and_new_scene_reset():
    scene = cornell(24)
    integ = splat_integrator(hemisphere_samples=32)
    mi.render(scene, integrator=integ, spp=1)
    n = len(integ.cache)
    integ.clear_cache()
    assert len(integ.cache) == 0
    mi.render(scene, integrator=integ, spp=1)
    assert integ.stats['new_records'] == len(integ.cache) > 0.8 * n
    other = cornell(24)
    mi.render(other, integrator=integ, spp=1)
    assert integ.stats['new_records'] == len(integ.cache)   # not reused across scenes


def test_save_load_round_trip(tmp_path):
    scene = cornell(32)
    integ = splat_integrator(hemisphere_samples=32)
    mi.render(scene, integrator=integ, spp=1)
    arrays = integ.cache.to_numpy()
    K = len(integ.cache)
    shapes = {'p': (K, 3), 'n': (K, 3), 'E': (K, 3), 'R': (K,), 'grad_r': (K, 3, 3),
              'grad_t': (K, 3, 3), 'near': (K, SECTORS)}
    assert {k: v.shape for k, v in arrays.items()} == shapes
    path = tmp_path / 'records.npz'
    integ.cache.save(path)
    loaded = RecordCache.load(path)
    for k, v in loaded.to_numpy().items():
        np.testing.assert_array_equal(v, arrays[k])
    # (equal up to the order of the parallel scatter-adds)
    np.testing.assert_allclose(np.array(integ.splat(loaded, scene)),
                               np.array(integ.splat(integ.cache, scene)), rtol=1e-5, atol=1e-7)
    empty = tmp_path / 'empty.npz'
    RecordCache().save(empty)
    assert len(RecordCache.load(empty)) == 0
    assert RecordCache.load(empty).accuracy is None


def test_cache_keeps_its_accuracy(tmp_path):
    """A cache stores the accuracy its records' radii were clamped for; it
    survives save/load, and records of another accuracy cannot join it."""
    scene = cornell(24)
    integ = splat_integrator(accuracy=0.3, hemisphere_samples=32)
    mi.render(scene, integrator=integ, spp=1)
    assert integ.cache.accuracy == 0.3 and len(integ.cache) > 0
    integ.cache.save(tmp_path / 'r.npz')
    loaded = RecordCache.load(tmp_path / 'r.npz')
    assert loaded.accuracy == 0.3 and len(loaded) == len(integ.cache)
    with pytest.raises(ValueError, match='accuracy 0.1'):
        loaded.append(integ.cache.records, 0.1)


def test_directional_reaches_survive_save_and_load(tmp_path):
    """Records with ``sector_bound``'s reaches save and load with them (and
    splat the same); a cache whose reaches hold NaN is refused."""
    scene = cornell(32)
    integ = splat_integrator(hemisphere_samples=32, sector_bound=1.0)
    mi.render(scene, integrator=integ, spp=1)
    arrays = integ.cache.to_numpy()
    assert np.isinf(arrays['near']).any() and np.isfinite(arrays['near']).any()
    path = tmp_path / 'records.npz'
    integ.cache.save(path)
    loaded = RecordCache.load(path)
    np.testing.assert_array_equal(loaded.to_numpy()['near'], arrays['near'])
    np.testing.assert_allclose(np.array(integ.splat(loaded, scene)),
                               np.array(integ.splat(integ.cache, scene)), rtol=1e-5, atol=1e-7)
    arrays['near'][0, 0] = np.nan
    np.savez(tmp_path / 'bad.npz', **arrays)
    with pytest.raises(ValueError, match="'near'"):
        RecordCache.load(tmp_path / 'bad.npz')
