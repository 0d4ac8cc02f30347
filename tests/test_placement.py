"""Parallel placement against the paper's sequential scan."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import SCENES, centre_camera, cornell, splat_integrator
from mi_splat import gbuffer, hemisphere, placement, splat
from mi_splat.gbuffer import SampleGrid
from mi_splat.evaluation.scenes import lawn
from mi_splat.kinds import IrradianceKind
from mi_splat.lights import LightRouting
from mi_splat.pipeline import KindRun, StageTimer, strata
from mi_splat.records import RecordCache
from mi_splat.settings import read


@pytest.mark.parametrize('res, a, spp', [(64, 0.3, 1), (48, 0.15, 2)])
def test_parallel_close_to_sequential(res, a, spp):
    """Both cover every valid sample; the parallel passes end within 25% of
    the sequential scan's record count at equal accuracy."""
    scene = cornell(res)
    counts, passes = {}, {}
    for mode in ('parallel', 'sequential'):
        integ = splat_integrator(accuracy=a, hemisphere_samples=32, placement=mode)
        img = np.array(mi.render(scene, integrator=integ, spp=spp, seed=3))
        assert integ.stats['uncovered'] == 0 and integ.stats['converged']
        assert np.all(np.isfinite(img))
        counts[mode], passes[mode] = integ.stats['records'], integ.stats['passes']
    assert counts['sequential'] > 50
    assert abs(counts['parallel'] - counts['sequential']) <= 0.25 * counts['sequential'], counts
    # the parallel passes place many records each (the sequential scan, one)
    assert passes['parallel'] <= 20 and passes['parallel'] * 5 < counts['parallel'], passes


DEFAULT_CELL = read().min_cell


def test_last_passes_keep_picks_a_splat_radius_apart():
    """Picks of one pass are computed blind to each other: with the passes'
    spacing floored near the smallest splat radius (the setting min_cell)
    there are fewer twin records than with a one-pixel floor, and no more
    than the sequential scan makes, every sample still covered (on the
    sun-and-sky Sponza, whose columns and arches leave slivers to the last
    passes; 810, 948 and 864 records when written)."""
    scene = mi.load_file(str(SCENES / 'sponza_sun_sky.xml'), res=80)
    counts = {}
    for name, mode, min_cell in (('floored', 'parallel', DEFAULT_CELL),
                                 ('one pixel', 'parallel', 0.25),
                                 ('sequential', 'sequential', DEFAULT_CELL)):
        integ = splat_integrator(accuracy=0.15, hemisphere_samples=32, placement=mode,
                                 min_radius=4, min_cell=min_cell)
        mi.render(scene, integrator=integ, spp=2, seed=3)
        assert integ.stats['uncovered'] == 0
        counts[name] = integ.stats['records']
    assert counts['floored'] <= 0.9 * counts['one pixel'], counts
    assert counts['floored'] <= counts['sequential'], counts


def test_floor_ends_where_passes_at_it_cover_little():
    """Thin poles: after the first passes what is left is slivers that a
    pass at the floor barely dents; the floor ends at once there, so
    placement takes hardly more passes than without it, and no more
    records."""
    scene = lawn(64, poles=300)
    out = {}
    for name, min_cell in (('floored', DEFAULT_CELL), ('one pixel', 0.25)):
        integ = splat_integrator(accuracy=0.15, hemisphere_samples=32, min_cell=min_cell)
        mi.render(scene, integrator=integ, spp=2, seed=3)
        assert integ.stats['uncovered'] == 0
        out[name] = (integ.stats['records'], integ.stats['passes'])
    assert out['floored'][0] <= out['one pixel'][0], out
    assert out['floored'][1] <= out['one pixel'][1] + 3, out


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
    settings = hemisphere.RecordSettings(hemisphere.Stratification.of(32), 2.0, 64.0)
    weighting = splat.Weighting(a)
    kind = IrradianceKind(RecordCache(), weighting, settings, LightRouting(scene), True)
    target = splat.SplatTarget.of(gb, sensor, grid)
    run = KindRun(kind, scene, target, StageTimer(), 0, read({'max_records': 10**6}))
    result, = placement.place_parallel(gb, grid, [run], start_cell=64, max_passes=64)
    assert result.uncovered == 0 and result.passes < 20
    fresh = splat.SplatBuffer(grid.count)
    splat.splat(result.records, target, fresh, weighting)
    valid = np.array(gb.valid)
    assert valid.mean() > 0.9
    assert np.all(np.array(fresh.w)[valid] >= 1 / a)
    np.testing.assert_allclose(np.array(fresh.w), np.array(run.buffer.w), rtol=1e-5)


def _ortho_cornell(res, rfilter):
    d = mi.cornell_box()
    T = mi.ScalarTransform4f
    d['sensor'] = {'type': 'orthographic',
                   'to_world': T().look_at(origin=[0, 0, 3.9], target=[0, 0, 0], up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                            'rfilter': {'type': rfilter}}}
    return mi.load_dict(d)


@pytest.mark.parametrize('camera', ['perspective', 'perspective, second band',
                                    'orthographic gaussian'])
def test_lean_gbuffer_gives_the_same_record_points(camera):
    """A lean G-buffer (what placement keeps: the geometric normal as its
    octahedral code, no footprint, no film positions with a box filter)
    gives each pick the point, normals and footprint of the full G-buffer,
    from the pick's camera ray generated again without the others."""
    scene = _ortho_cornell(40, 'gaussian') if 'orthographic' in camera else cornell(40)
    sensor = scene.sensors()[0]
    grid = SampleGrid.of(sensor.film(), 3)
    if 'band' in camera:
        grid = grid.bands(grid.count // 2)[1]
        assert grid.first > 0
    full = gbuffer.build(scene, sensor, None, grid, strata=strata(grid, 5, 1))
    lean = gbuffer.build(scene, sensor, None, grid, strata=strata(grid, 5, 1), lean=True)
    assert lean.ng is None and lean.footprint is None
    assert (lean.pos is None) == ('perspective' in camera)
    np.testing.assert_array_equal(np.array(lean.positions(grid)), np.array(full.pos))
    sel = np.sort(np.random.default_rng(1).choice(grid.count, 300, replace=False))
    index = mi.UInt32(sel.astype(np.uint32))
    ray, _, _ = gbuffer.camera_rays(sensor, grid, strata(grid, 5, 1, index), index=index)
    p, n, ng, footprint = gbuffer.record_points(lean, ray, index)
    np.testing.assert_array_equal(np.array(p), np.array(full.p)[:, sel])
    np.testing.assert_array_equal(np.array(n), np.array(full.n)[:, sel])
    hit = np.array(full.hit)[sel]
    assert hit.mean() > 0.8
    assert np.all(_angle(np.array(ng), np.array(full.ng)[:, sel])[hit] < 1e-4)
    np.testing.assert_allclose(np.array(footprint)[hit], np.array(full.footprint)[sel][hit],
                               rtol=1e-4)


def test_footprint_follows_the_surface_foreshortening():
    """The radius bounds' pixel footprint on a plane tilted against the view,
    at the image centre (the same depth): the pixel's size there (about 2 t
    tan(fov/2) / width) over the cosine of the view angle, that cosine at
    least gbuffer.GRAZING_COS (a factor of 2 at most)."""
    res = 33
    centre = (res // 2) * res + res // 2
    sizes = {}
    for tilt in (0, 45, 70):
        scene = mi.load_dict({'type': 'scene', 'sensor': centre_camera(res), 'plane': {
            'type': 'rectangle', 'to_world': mi.ScalarTransform4f().translate([0, 0, 2])
            .rotate([1, 0, 0], 180 + tilt).scale(3)}})
        sensor = scene.sensors()[0]
        grid = SampleGrid.centres(sensor.film())
        gb = gbuffer.build(scene, sensor, None, grid, centered=True)
        assert float(np.array(gb.p)[2, centre]) == pytest.approx(2.0, rel=1e-5)
        sizes[tilt] = float(np.array(gb.footprint)[centre])
    assert sizes[0] == pytest.approx(2 * 2 * np.tan(np.radians(30)) / res, rel=0.01)
    assert sizes[45] / sizes[0] == pytest.approx(2 ** 0.5, rel=1e-4)
    assert sizes[70] / sizes[0] == pytest.approx(1 / gbuffer.GRAZING_COS, rel=1e-4)


def test_octahedral_normals_within_a_tenth_of_a_milliradian():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(3, 4000))
    v = np.concatenate([v / np.linalg.norm(v, axis=0), np.eye(3), -np.eye(3)], axis=1)
    back = np.array(gbuffer.from_octahedral(gbuffer.octahedral(mi.Vector3f(v))))
    assert np.all(_angle(back, v) < 1e-4)


def _angle(a, b):
    """Angles between the columns of ``a`` and ``b`` (accurate when small)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b, axis=0), axis=0), np.sum(a * b, axis=0))


def test_record_bound_is_reported():
    """Hitting max_records stops placement, reports the uncovered samples and
    still returns a finite image."""
    scene = cornell(32)
    integ = splat_integrator(accuracy=0.2, hemisphere_samples=32, max_records=10)
    img = np.array(mi.render(scene, integrator=integ, spp=1))
    assert integ.stats['records'] == 10
    assert integ.stats['uncovered'] > 0 and not integ.stats['converged']
    assert np.all(np.isfinite(img))
