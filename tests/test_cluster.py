"""Reference jobs on a Dask cluster (`LocalCluster`, 2 worker processes):
the image equals the in-process one bit for bit, also when a worker dies
mid-job; passes already on disk are not rendered again; a scheduler that
cannot be reached is a clear error within seconds; a scene object cannot
travel."""

import os
import threading
import time

import numpy as np
import pytest

from conftest import SCENES

pytest.importorskip('distributed', reason="Dask's distributed (the cluster extra) is absent")

from distributed import Client, LocalCluster  # noqa: E402

from mi_splat import cluster, reference as refmod  # noqa: E402

SCENE = SCENES / 'cornell_box.xml'


def _halves(tmp, res, spp, **kw):
    r = refmod.reference(SCENE, res, spp=spp, cache_dir=tmp, show_progress=False, **kw)
    return r.half_a, r.half_b


def test_cluster_reference_equals_the_in_process_one(tmp_path):
    local = _halves(tmp_path / 'here', 32, 1024)
    far = _halves(tmp_path / 'cluster', 32, 1024, cluster='local:2')
    for a, b in zip(local, far):
        assert a.tobytes() == b.tobytes()
    assert not any((tmp_path / 'cluster' / 'passes').glob('*/*.npy'))   # (removed when done)


def test_a_worker_killed_mid_job_changes_nothing(tmp_path):
    """One worker is killed once the first pass is on disk, while the other
    passes run; Dask runs its tasks again on a worker (the nanny's new one)
    and the halves are the in-process ones."""
    res, spp = 64, 4096
    local = _halves(tmp_path / 'here', res, spp)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as lc, Client(lc) as c:
        parts = tmp_path / 'cluster' / 'passes'
        killed = []

        def kill_one():
            deadline = time.time() + 60
            while time.time() < deadline and not any(parts.glob('*/*.npy')):
                time.sleep(0.05)
            worker = sorted(c.scheduler_info()['workers'])[0]
            try:
                c.run(os._exit, 1, workers=[worker], wait=False)
            except Exception:  # noqa: BLE001  (the worker dies answering)
                pass
            killed.append(worker)
        t = threading.Thread(target=kill_one)
        t.start()
        far = _halves(tmp_path / 'cluster', res, spp, cluster=lc.scheduler_address)
        t.join(timeout=90)
    assert killed
    for a, b in zip(local, far):
        assert a.tobytes() == b.tobytes()


def test_passes_on_disk_are_not_rendered_again(tmp_path):
    """A job cut short leaves its finished passes: the next run takes them
    as they are (here a planted pass of zeros, which shows in half a: it is
    the planted pass and the real second pass, combined)."""
    import mitsuba as mi
    plan = refmod.passes(512, 1)
    assert len(plan) == 2
    full = refmod.reference(SCENE, 32, spp=1024, cache_dir=tmp_path / 'ref',
                            show_progress=False)
    key = refmod.reference_key(SCENE, 32, 1024, 3)
    parts = tmp_path / 'kept' / 'passes' / f'cornell_box_32_path3_1024spp_{key}'
    parts.mkdir(parents=True)
    zeros = np.zeros_like(full.half_a)
    np.save(parts / '0_0.npy', zeros)
    kept = refmod.reference(SCENE, 32, spp=1024, cache_dir=tmp_path / 'kept',
                            show_progress=False, cluster='local:2')
    second = refmod._render_pass(str(SCENE.resolve()), 32, 3, plan[1][0], plan[1][1],
                                 mi.variant())
    refmod._SCENES.clear()      # (a scene left alive changes later kernels)
    assert kept.half_a.tobytes() == refmod.combine([zeros, second], plan).tobytes()
    assert kept.half_b.tobytes() == full.half_b.tobytes()


def test_unreachable_scheduler_is_a_clear_error_in_seconds():
    t = time.perf_counter()
    with pytest.raises(ConnectionError, match='cannot reach the Dask scheduler'):
        with cluster.client('tcp://127.0.0.1:1', timeout=2):
            pass
    assert time.perf_counter() - t < 10


def test_scene_objects_cannot_travel():
    import mitsuba as mi
    with pytest.raises(TypeError, match='named by its XML file'):
        refmod.reference(mi.load_dict(mi.cornell_box()), 16, spp=4)
    with pytest.raises(ValueError, match="not 'local'"):
        with cluster.client('somewhere'):
            pass


def test_check_runs_one_task_per_scene(tmp_path):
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
    far = check.run(targets, out_dir=tmp_path / 'far', cluster='local:2', **kw)
    assert [r.status for r in far] == [r.status for r in here] == ['ok', 'refused']
    assert far[0].records == here[0].records
    assert far[0].brightness == pytest.approx(here[0].brightness, rel=1e-6)   # (atomics)
    assert far[1].reason == here[1].reason
    assert (tmp_path / 'far' / 'index.md').exists()
