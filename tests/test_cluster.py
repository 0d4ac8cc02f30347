"""Jobs on a Dask cluster (`LocalCluster`, 2 worker processes, small
scenes): a reference equals the in-process one bit for bit (also through
the CLI, and when a worker is killed mid-job); chunks already on disk are
not rendered again; a scheduler that cannot be reached is a clear error
within seconds; a scene object cannot travel, a function-named one does;
workers get their cores; the sweep's error columns, the frozen-cache
animation and the walkthrough CLI on a cluster."""

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from conftest import SCENES

pytest.importorskip('distributed', reason="Dask's distributed (the cluster extra) is absent")

from distributed import LocalCluster  # noqa: E402

from mi_splat import cluster, reference as refmod  # noqa: E402

SCENE = SCENES / 'cornell_box.xml'


@pytest.fixture(scope='module')
def local2():
    """The address of one ``'local:2'`` cluster (2 pinned one-core worker
    processes) that the jobs of these tests share: each job connects to it
    as to any scheduler (starting one a test cost a third of the time)."""
    with cluster.client('local:2') as c:
        yield c.scheduler.address


def _halves_of(scene, tmp, res, spp, **kw):
    r = refmod.reference(scene, res, spp=spp, cache_dir=tmp, show_progress=False, **kw)
    return r.half_a, r.half_b


def _halves(tmp, res, spp, **kw):
    return _halves_of(SCENE, tmp, res, spp, **kw)


def test_cluster_reference_equals_the_in_process_one(tmp_path, monkeypatch, local2):
    monkeypatch.setattr(refmod, 'CHUNK_SAMPLES', 32 * 32 * 256)     # (2 chunks a half)
    local = _halves(tmp_path / 'here', 32, 1024)
    far = _halves(tmp_path / 'cluster', 32, 1024, cluster=local2)
    for a, b in zip(local, far):
        assert a.tobytes() == b.tobytes()
    assert not any((tmp_path / 'cluster' / 'passes').glob('*/*.npy'))   # (removed when done)


def test_a_worker_killed_mid_job_changes_nothing(tmp_path, monkeypatch, local2):
    """One worker process is killed (SIGKILL) once the first chunk is on
    disk, while the other chunks run; Dask runs its tasks again on a worker
    (the nanny's new one) and the halves are the in-process ones.  Other
    clients live in this process (``local2``'s, and those of the jobs before,
    as in a notebook): the retried tasks are awaited on the job's own
    client's loop (on the default client's, 2 runs in 5 failed)."""
    res, spp = 64, 2048
    monkeypatch.setattr(refmod, 'CHUNK_SAMPLES', res * res * 128)   # (8 chunks a half)
    local = _halves(tmp_path / 'here', res, spp)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as lc:
        def worker_pids():
            return {n.process.pid for n in lc.workers.values() if n.process}
        parts = tmp_path / 'cluster' / 'passes'
        pids = dict(enumerate(sorted(worker_pids())))
        killed = []

        def kill_one():
            deadline = time.time() + 60
            while time.time() < deadline and not any(parts.glob('*/[01]_*.npy')):
                time.sleep(0.02)
            done = len(list(parts.glob('*/[01]_*.npy')))
            os.kill(sorted(pids.values())[0], signal.SIGKILL)
            killed.append(done)
        t = threading.Thread(target=kill_one)
        t.start()
        far = _halves(tmp_path / 'cluster', res, spp, cluster=lc.scheduler_address)
        t.join(timeout=90)
        after = worker_pids()
    assert killed and killed[0] < 16                    # (killed with chunks still to run)
    assert sorted(pids.values())[0] not in after
    for a, b in zip(local, far):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize('on_cluster', [False, True])
def test_chunks_on_disk_are_not_rendered_again(tmp_path, monkeypatch, request, on_cluster):
    """A job cut short (on a cluster or in this process) leaves its finished
    chunks and its folded sums; the next run takes them as they are: here a
    planted chunk of zeros (half a's first) and a planted fold of zeros
    holding half b's first chunk, so each half is its second chunk alone."""
    import mitsuba as mi
    monkeypatch.setattr(refmod, 'CHUNK_SAMPLES', 32 * 32 * 256)     # (a pass a chunk)
    plans = [refmod.chunks(512, 1 + h, 32 * 32) for h in (0, 1)]
    assert [len(p) for p in plans] == [2, 2]
    seconds = [refmod._render_chunk(str(SCENE.resolve()), 32, 3, plan[1], mi.variant())
               for plan in plans]
    cluster._SCENE.clear()      # (a scene left alive changes later kernels)
    key = refmod.reference_key(SCENE, 32, 1024, 3)
    parts = tmp_path / 'passes' / f'cornell_box_32_path3_1024spp_{key}'
    parts.mkdir(parents=True)
    zeros = np.zeros_like(seconds[0])
    np.save(parts / '0_0.npy', zeros)
    np.save(parts / 'fold_1_1.npy', zeros)
    (parts / 'fold_1.json').write_text(json.dumps({'next': 1, 'file': 'fold_1_1.npy'}))
    kept = refmod.reference(SCENE, 32, spp=1024, cache_dir=tmp_path, show_progress=False,
                            cluster=request.getfixturevalue('local2') if on_cluster else None)
    for half, second in zip((kept.half_a, kept.half_b), seconds):
        assert half.tobytes() == ((zeros + second) / 512).astype(np.float32).tobytes()
    assert not parts.exists()


def test_a_scene_named_by_a_function_travels(tmp_path, local2):
    """``'module:function'`` returning the scene dict: the function takes
    no ``res``, so the films of its dict are set to it; the cluster's
    workers (one Dr.Jit thread each, the cores split between them) give the
    in-process image to the rounding of the film's atomic sums (this film's
    Gaussian filter adds samples of neighbouring blocks of lanes into a
    pixel in the order the threads run: bit for bit needs a box filter)."""
    name = 'mitsuba:cornell_box'
    local = _halves_of(name, tmp_path / 'here', 24, 512)
    assert local[0].shape == (24, 24, 3)
    far = _halves_of(name, tmp_path / 'cluster', 24, 512, cluster=local2)
    for a, b in zip(local, far):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)


def test_workers_get_the_cores_split_between_them(local2):
    """Each of 2 local workers pinned to its half of the cores, its renders
    on as many Dr.Jit threads; also a worker the nanny starts again after a
    client reached the cluster by its address (that client's plugin sets the
    threads and leaves the pinning one in place)."""
    with cluster.client(local2) as c:
        c.restart_workers([sorted(c.scheduler_info()['workers'])[0]])
        got = sorted(c.run(cluster.threads).values(), key=lambda t: t[1])
    share = max(1, cluster.cores() // 2)
    assert [n for n, _ in got] == [share] * 2
    assert [len(cpus) for _, cpus in got] == [share] * 2
    if cluster.cores() >= 2:
        assert not set(got[0][1]) & set(got[1][1])


def test_unreachable_scheduler_is_a_clear_error_in_seconds(tmp_path, monkeypatch):
    """A reference job aimed at a scheduler that is not there: the error
    within seconds, and nothing written into the reference cache."""
    monkeypatch.setattr(cluster, 'CONNECT_TIMEOUT', 2.0)
    t = time.perf_counter()
    with pytest.raises(ConnectionError, match='cannot reach the Dask scheduler'):
        refmod.reference(SCENE, 16, spp=64, cache_dir=tmp_path / 'refs', show_progress=False,
                         cluster='tcp://127.0.0.1:1')
    assert time.perf_counter() - t < 10
    assert not (tmp_path / 'refs').exists() or not any((tmp_path / 'refs').rglob('*'))


def test_reference_cli_writes_the_same_file_on_a_cluster(tmp_path, monkeypatch):
    """``python -m mi_splat reference SCENE --res R --spp N --cluster local:2
    -o ref.exr`` writes the file the same command writes without a cluster,
    byte for byte."""
    from mi_splat.cli import main
    files = []
    for i, extra in enumerate(([], ['--cluster', 'local:2'])):
        monkeypatch.setattr(refmod, 'DEFAULT_DIR', tmp_path / f'cache{i}' / 'references')
        files.append(tmp_path / f'ref{i}.exr')
        assert main(['reference', str(SCENE), '--res', '32', '--spp', '512',
                     '-o', str(files[-1])] + extra) == 0
    assert files[0].read_bytes() == files[1].read_bytes()


def test_scene_objects_cannot_travel():
    import mitsuba as mi
    for scene in (mi.load_dict(mi.cornell_box()), mi.cornell_box()):
        with pytest.raises(TypeError, match="by its XML file, or by an importable function"):
            refmod.reference(scene, 16, spp=4)
    with pytest.raises(ValueError, match='cannot import it'):
        refmod.reference('mitsuba:no_such_scene', 16, spp=4)
    with pytest.raises(ValueError, match="not 'local'"):
        with cluster.client('somewhere'):
            pass


def test_check_runs_one_task_per_scene(tmp_path, local2):
    """``check`` on a cluster: one task per scene, the same rows as in this
    process where they do not depend on time (the splat's records, its
    brightness to the rounding of its atomic sums, the refusal of a scene
    that cannot render)."""
    from mi_splat import check
    bad = tmp_path / 'bad.xml'
    bad.write_text('<scene version="3.0.0"><shape type="no_such_plugin"/></scene>')
    targets = [str(SCENES / 'cornell_box.xml'), str(bad)]
    kw = dict(res=24, spp=2, ref_spp=16, cache_dir=tmp_path / 'refs', show_progress=False)
    here = check.run(targets, out_dir=tmp_path / 'here', **kw)
    far = check.run(targets, out_dir=tmp_path / 'far', cluster=local2, **kw)
    assert [r.status for r in far] == [r.status for r in here] == ['ok', 'refused']
    assert far[0].records == here[0].records
    assert far[0].brightness == pytest.approx(here[0].brightness, rel=1e-6)   # (atomics)
    assert far[1].reason == here[1].reason
    assert (tmp_path / 'far' / 'index.md').exists()


def test_sweep_on_a_cluster_has_the_in_process_errors(tmp_path, local2):
    """One task per grid point: the error columns are the in-process ones
    (the splat's to the rounding of its atomic sums); every worker that ran
    a point timed its own ``path`` curve, against which that point's
    speedup is measured."""
    from mi_splat.evaluation import sweep
    config = sweep.SweepConfig(accuracies=(0.5, 0.2), hemisphere_samples=(32,), splat_spp=(1,),
                               emitter_samples=(2,), path_spp=(2, 8), reference_spp=256,
                               denoised=False)
    kw = dict(show_progress=False, cache_dir=tmp_path / 'refs')
    here = sweep.run_sweep(SCENE, 24, config, **kw)
    far = sweep.run_sweep(SCENE, 24, config, cluster=local2, **kw)

    def errors(result, method):
        return sorted((r['accuracy'], r['spp'], r['relmse'], r['flip']) for r in result.rows
                      if r['method'] == method)
    assert {r['worker'] for r in here.rows} == {'local'}
    workers = {r['worker'] for r in far.rows if r['method'] == 'radiance_cache_splat'}
    assert workers and 'local' not in workers
    paths = [r for r in far.rows if r['method'] == 'path']
    assert {r['worker'] for r in paths} == workers         # (a curve per worker)
    for w in workers:
        assert errors(here, 'path') == errors(sweep.SweepResult(
            [r for r in paths if r['worker'] == w]), 'path')
    for a, b in zip(errors(here, 'radiance_cache_splat'), errors(far, 'radiance_cache_splat')):
        assert a[:2] == b[:2] and a[2:] == pytest.approx(b[2:], rel=1e-5)
    assert all(np.isfinite(r['speedup']) for r in far.speedups())


def test_animation_from_a_frozen_cache_across_workers(tmp_path, local2):
    """The cache built once over the key frames and saved; the frames, two
    a task, rendered from it on two workers, equal those rendered here, and
    none adds a record."""
    from test_walkthrough import orbit

    from mi_splat.walkthrough import animation, flicker
    path = orbit(3)
    params = {'type': 'radiance_cache_splat', 'hemisphere_samples': 64, 'accuracy': 0.5}
    kw = dict(res=24, integrator_params=params, times=path.times()[:6], frames_per_task=2,
              show_progress=False)
    here = animation(SCENE, path, tmp_path / 'here', **kw)
    far = animation(SCENE, path, tmp_path / 'far', cluster=local2, **kw)
    assert here.key_frames == 3 and here.records == far.records > 0
    assert len(far.frames) == 6
    for a, b in zip(here.frames, far.frames):
        assert a.time == b.time and b.stats['new_records'] == 0
        np.testing.assert_allclose(a.rgb, b.rgb, rtol=1e-5, atol=1e-6)
    assert np.isfinite(flicker([f.indirect for f in far.frames]))


def test_walkthrough_cli_frozen_on_a_cluster(tmp_path, capsys, local2):
    from mi_splat.cli import main
    path_file = tmp_path / 'poses.json'
    path_file.write_text(json.dumps({'fps': 4, 'poses': [
        {'time': 0, 'origin': [0, 0, 3.9], 'target': [0, 0, 0]},
        {'time': 0.5, 'origin': [0.3, 0.1, 3.6], 'target': [0, 0, 0]}]}))
    out = tmp_path / 'walk.gif'
    rc = main(['walkthrough', str(SCENE), '--path', str(path_file), '-o', str(out),
               '--res', '24', '--hemisphere-samples', '32', '--reference-spp', '0',
               '--reference-res', '12', '--frozen', '--cluster', local2,
               '--frames-per-task', '2', '--compare-sequential'])
    assert rc == 0 and out.exists()
    text = capsys.readouterr().out
    report = json.loads(text[text.index('{'):text.rindex('}') + 1])
    assert report['frames'] == 3 and report['key_frames'] == 2
    assert report['cache_records'] > 0 and report['records'] == report['cache_records']
    assert np.isfinite(report['flicker_splat']) and np.isfinite(report['flicker_sequential'])
    assert (tmp_path / 'irradiance_records.npz').exists()


def test_workers_with_several_threads_are_named(capsys):
    """A scheduler whose workers run several tasks at once: the job says so
    (one task at a time is what the jobs' timings and sizes assume)."""
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      dashboard_address=None) as lc:
        with cluster.client(lc.scheduler_address):
            pass
    assert 'run several tasks at once' in capsys.readouterr().err
