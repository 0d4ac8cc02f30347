"""Parallel placement against the paper's sequential scan."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, splat_integrator
from mi_splat import gbuffer, hemisphere, placement, splat
from mi_splat.gbuffer import SampleGrid


@pytest.mark.parametrize('res, a, spp', [(64, 0.3, 1), (48, 0.15, 2)])
def test_parallel_close_to_sequential(res, a, spp):
    """Both cover every valid sample; the parallel passes end within 25% of
    the sequential scan's record count at equal accuracy."""
    scene = cornell(res)
    counts = {}
    for mode in ('parallel', 'sequential'):
        integ = splat_integrator(accuracy=a, hemisphere_samples=32, placement=mode)
        img = np.array(mi.render(scene, integrator=integ, spp=spp, seed=3))
        assert integ.stats['uncovered'] == 0 and integ.stats['converged']
        assert np.all(np.isfinite(img))
        counts[mode] = integ.stats['records']
    assert counts['sequential'] > 50
    assert abs(counts['parallel'] - counts['sequential']) <= 0.25 * counts['sequential'], counts
    # passes, not records, set the number of parallel steps
    assert integ.stats['passes'] == counts['sequential']


def test_every_valid_sample_covered():
    """Re-splatting the placed records from scratch covers every valid sample
    (Eq. 3 holds for at least one record at each), and the passes are few."""
    scene = cornell(56)
    sensor = scene.sensors()[0]
    a = 0.2
    grid = SampleGrid.of(sensor.film(), 2)
    sampler = sensor.sampler().clone()
    sampler.set_sample_count(2)
    sampler.seed(0, grid.count)
    gb = gbuffer.build(scene, sensor, sampler, grid)
    settings = hemisphere.RecordSettings(hemisphere.Stratification.of(32), a, 2.0, 64.0)
    buffer = splat.SplatBuffer(grid.count, a)
    kind = placement.RecordKind(
        buffer, gb.valid,
        compute=lambda pts, i: hemisphere.compute_records(scene, pts, settings, seed=i),
        splat_new=lambda r: splat.splat(r, gb, sensor, grid, buffer), max_new=10**6)
    result, = placement.place_parallel(gb, grid, [kind], start_cell=64, max_passes=64)
    assert result.uncovered == 0 and result.passes < 20
    fresh = splat.SplatBuffer(grid.count, a)
    splat.splat(result.records, gb, sensor, grid, fresh)
    valid = np.array(gb.valid)
    assert valid.mean() > 0.9
    assert np.all(np.array(fresh.w)[valid] >= 1 / a)
    np.testing.assert_allclose(np.array(fresh.w), np.array(buffer.w), rtol=1e-5)


def test_record_bound_is_reported():
    """Hitting max_records stops placement, reports the uncovered samples and
    still returns a finite image."""
    scene = cornell(32)
    integ = splat_integrator(accuracy=0.2, hemisphere_samples=32, max_records=10)
    img = np.array(mi.render(scene, integrator=integ, spp=1))
    assert integ.stats['records'] == 10
    assert integ.stats['uncovered'] > 0 and not integ.stats['converged']
    assert np.all(np.isfinite(img))
