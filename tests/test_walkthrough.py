"""Progressive rendering and walkthroughs (paper, Section 6.2): camera
paths, per-frame record budgets, hole filling, temporal stability, kernel
reuse, the CLI."""

import json

import numpy as np
import pytest

import mi_splat
from conftest import ROOT, SCENES, cornell, splat_integrator
from mi_splat.walkthrough import CameraPath, Walkthrough, flicker, set_pose


def orbit(n=3, radius=0.4, z=3.6, fps=10):
    """A short path in front of the Cornell box."""
    poses = [{'time': 0.5 * i, 'origin': [radius * np.sin(i), 0.1 * i, z - 0.2 * i],
              'target': [0, 0, 0], 'up': [0, 1, 0]} for i in range(n)]
    return CameraPath.from_dict({'fps': fps, 'poses': poses})


def test_path_interpolates_through_poses():
    path = orbit(4)
    for p in path.poses:
        q = path.at(p.time)
        np.testing.assert_allclose(q.origin, p.origin, atol=1e-12)
        np.testing.assert_allclose(q.target, p.target, atol=1e-12)
    # smooth: velocity continuous across a keyframe
    h = 1e-4
    t = path.poses[1].time
    v_in = (path.at(t).origin - path.at(t - h).origin) / h
    v_out = (path.at(t + h).origin - path.at(t).origin) / h
    np.testing.assert_allclose(v_in, v_out, atol=1e-2 * np.linalg.norm(v_in))
    assert len(orbit(3).times()) == 11


@pytest.mark.parametrize('bad, match', [
    ({'poses': []}, 'at least one pose'),
    ({'poses': [{'time': 0, 'origin': [0, 0, 1]}]}, 'target'),
    ({'poses': [{'time': 0, 'origin': [0, 0, 1], 'target': [0, 0, 1]}]}, 'own origin'),
    ({'fps': 0, 'poses': [{'time': 0, 'origin': [0, 0, 1], 'target': [0, 0, 0]}]}, 'fps'),
    ({'poses': [{'time': 0, 'origin': [0, 1], 'target': [0, 0, 0]}]}, '3-vectors'),
])
def test_path_rejects_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        CameraPath.from_dict(bad)


@pytest.fixture(scope='module')
def filled():
    """A walkthrough with a budget of 40 records per frame, run twice along
    the path: the first pass fills the cache, the second finds it full."""
    scene = cornell(48)
    integ = splat_integrator(accuracy=0.3, hemisphere_samples=128, emitter_samples=2)
    path = orbit()
    walk = Walkthrough(scene, path, integ, max_new_records=40)
    snapshots, frames = [], []
    for t in list(path.times()) * 2:
        frames.append(walk.frame(t))
        snapshots.append(integ.cache.to_numpy())
    return scene, integ, path, walk, frames, snapshots


def test_budget_and_holes(filled):
    """Never more than the budget per frame; every frame finite, with indirect
    light at every sample records serve, covered or not yet."""
    *_, frames, _ = filled
    assert all(f.stats['new_records'] <= 40 for f in frames)
    assert frames[0].stats['new_records'] == 40 and frames[0].stats['covered'] < 1.0
    for f in frames:
        assert np.all(np.isfinite(f.rgb)) and f.rgb.min() >= 0
    first = frames[0].indirect.sum(-1)
    # Hole filling: the first frame has as many lit pixels as the converged one
    assert np.count_nonzero(first > 0) >= 0.98 * np.count_nonzero(frames[-1].indirect.sum(-1) > 0)
    assert frames[-1].stats['covered'] == 1.0 and frames[-1].stats['new_records'] == 0


def test_records_are_never_recomputed(filled):
    """Each frame's cache starts with the previous frame's records, unchanged."""
    *_, frames, snapshots = filled
    for before, after, f in zip(snapshots, snapshots[1:], frames[1:]):
        k = len(before['R'])
        assert len(after['R']) == k + f.stats['new_records']
        for name in before:
            np.testing.assert_array_equal(after[name][:k], before[name])


def test_static_camera_is_still_once_full(filled):
    scene, integ, path, walk, frames, _ = filled
    t = path.times()[-1]
    a, b = walk.frame(t), walk.frame(t)
    assert a.stats['new_records'] == 0 == b.stats['new_records']
    np.testing.assert_allclose(a.indirect, b.indirect, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(a.rgb, b.rgb, rtol=1e-5, atol=1e-7)


def test_full_cache_frame_equals_fresh_render(filled, tmp_path):
    """The last frame equals a new integrator, given the same records,
    rendering that pose from scratch (no new records needed)."""
    scene, integ, path, walk, frames, _ = filled
    integ.cache.save(tmp_path / 'records.npz')
    fresh = splat_integrator(**integ.parameters())
    fresh.cache = mi_splat.RecordCache.load(tmp_path / 'records.npz')
    with fresh.bound(scene):      # the records belong to this scene
        pass
    set_pose(scene.sensors()[0], path, path.times()[-1])
    layers = fresh.render_layers(scene, seed=walk.seed, spp=walk.spp, names=('rgb', 'indirect'))
    assert fresh.stats['new_records'] == 0
    np.testing.assert_allclose(layers['indirect'], frames[-1].indirect, rtol=1e-4, atol=1e-6)


def test_moving_camera_compiles_nothing(filled):
    """Moving the camera to new poses reuses every compiled kernel: frame
    time is ray casting and splatting, not JIT.  (Poses between the frames
    of a filled path, with no new records allowed, so that only the camera
    changes; a record batch of a new width-1 shape may compile once.)"""
    scene, integ, path, walk, frames, _ = filled
    other = Walkthrough(scene, orbit(3, radius=0.35, z=3.55), integ, max_new_records=40)
    times = other.path.times()
    for t in times:                               # fill along the new path
        other.frame(t)
    other.max_new_records = 0
    launched = compiled = 0
    for t in times[:-1] + 0.37 * (times[1] - times[0]):
        other.frame(t)
        jit = integ.stats['jit']          # (the render's own kernel log)
        launched += jit['cached'] + jit['disk'] + jit['compiled']
        compiled += jit['compiled']
    assert launched and not compiled, f'{compiled} of {launched} kernels compiled'


def test_flicker_measure():
    still = [np.ones((4, 4, 3))] * 3
    assert flicker(still) == 0.0
    alternating = [np.ones((4, 4, 3)), 2 * np.ones((4, 4, 3)), np.ones((4, 4, 3))]
    assert flicker(alternating) == pytest.approx(1.0 / (4.0 / 3.0))


def test_walkthrough_cli(tmp_path):
    from mi_splat.cli import main
    path_file = tmp_path / 'poses.json'
    path_file.write_text(json.dumps({'fps': 4, 'poses': [
        {'time': 0, 'origin': [0, 0, 3.9], 'target': [0, 0, 0]},
        {'time': 0.5, 'origin': [0.3, 0.1, 3.6], 'target': [0, 0, 0]}]}))
    out = tmp_path / 'walk.mp4'
    rc = main(['walkthrough', str(SCENES / 'cornell_box.xml'), '--path', str(path_file),
               '-o', str(out), '--res', '32', '--max-new-records', '20',
               '--hemisphere-samples', '64', '--reference-spp', '16', '--reference-res', '16'])
    assert rc == 0
    video = out if out.exists() else out.with_suffix('.gif')
    assert video.exists() and video.stat().st_size > 0
    rows = video.with_suffix('.csv').read_text().strip().split('\n')
    assert rows[0].startswith('frame,time,seconds,new_records,records,covered')
    assert len(rows) == 1 + 3


def test_sponza_path_file_loads():
    path = CameraPath.load(ROOT / 'scenes' / 'sponza_walkthrough.json')
    assert path.duration > 0 and len(path.times()) > 10


def test_video_writer_formats(tmp_path):
    """MP4 through imageio-ffmpeg, GIF when asked (the fallback format)."""
    from mi_splat.io import write_video
    frames = [np.full((16, 24, 3), 40 * i, np.uint8) for i in range(4)]
    mp4 = write_video(tmp_path / 'a.mp4', frames, fps=4)
    gif = write_video(tmp_path / 'b.gif', frames, fps=4)
    assert mp4.suffix == '.mp4' and mp4.stat().st_size > 0
    assert gif.suffix == '.gif' and gif.stat().st_size > 0
    import imageio.v2 as imageio
    assert len(imageio.mimread(str(gif))) == 4
