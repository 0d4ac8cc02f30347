"""The speed-against-accuracy sweep: CSV, charts, equal-error speedups."""

import csv
import os
import subprocess
import sys

import numpy as np

from conftest import ROOT, SCENES, VARIANT
from mi_splat.evaluation import denoise, sweep
from mi_splat.evaluation.metrics import equal_error_time


def test_equal_error_time_interpolates_in_log_space():
    curve = [(1.0, 1e-2), (4.0, 2.5e-3)]            # error ~ 1 / time
    assert np.isclose(equal_error_time(curve, 5e-3), 2.0)
    assert np.isclose(equal_error_time(curve, 1.25e-3), 8.0)   # extrapolated
    assert np.isclose(equal_error_time(curve, 2e-2), 0.5)


def test_sweep_small(tmp_path):
    config = sweep.SweepConfig(accuracies=(0.5, 0.1), hemisphere_samples=(64,),
                               splat_spp=(2,), emitter_samples=(4,), path_spp=(2, 8, 32),
                               reference_spp=512)
    result = sweep.run_sweep(SCENES / 'cornell_box.xml', 48, config, show_progress=False,
                             cache_dir=tmp_path / 'refs')
    denoised = 3 + 2 if denoise.available() else 0     # path + OIDN; the splat denoised
    assert len(result.rows) == 2 + 3 + denoised
    for r in result.rows:
        assert r['seconds'] > 0 and r['compile_seconds'] >= 0
        assert np.isfinite(r['relmse']) and 0 <= r['flip'] <= 1
    path = sorted((r for r in result.rows if r['method'] == 'path'), key=lambda r: r['spp'])
    assert path[0]['relmse'] > path[-1]['relmse']          # path converges
    splat = {r['accuracy']: r for r in result.rows if r['method'] == 'radiance_cache_splat'}
    assert splat[0.1]['records'] > splat[0.5]['records']
    assert sorted(r['method'] for r in result.speedups()) == (
        [sweep.SPLAT] * 2 + ([sweep.SPLAT_DENOISED] * 2 if denoised else []))
    for r in result.speedups():
        assert r['path_seconds'] > 0 and np.isfinite(r['speedup'])
        assert not denoised or (r['oidn_seconds'] > 0 and np.isfinite(r['speedup_oidn']))
    # (path + OIDN's own accuracy: tests/test_denoise.py; at 48 px it
    # blurs more than it removes)
    sweep.write_csv(result, tmp_path / 'out.csv')
    rows = list(csv.DictReader(open(tmp_path / 'out.csv')))
    assert len(rows) == 5 + denoised and set(sweep.FIELDS) == set(rows[0])
    sweep.plot(result, tmp_path / 'chart.png')
    assert (tmp_path / 'chart.png').stat().st_size > 1000
    assert 'speedup' in sweep.summary(result)


def test_first_render_in_a_new_process():
    """The first render in a new process, for the splat (with an empty
    kernel cache it compiles, with the kernels on disk it does not) and for
    path: seconds that benchmarks and charts report beside warm ones."""
    from mi_splat.evaluation.first import first_render
    scene = SCENES / 'cornell_box.xml'
    params = {'type': 'radiance_cache_splat', 'hemisphere_samples': 32}
    empty = first_render(scene, 16, 1, params, empty_cache=True)
    disk = first_render(scene, 16, 1, params)
    path = first_render(scene, 16, 1, None)
    assert empty['compiled'] > 5 and disk['compiled'] == 0
    assert empty['seconds'] > disk['seconds'] > 0 and path['seconds'] > 0
    assert path['compiled'] is None and empty['launches'] > 0


def test_reference_command_caches(tmp_path):
    env = {'MI_SPLAT_CACHE': str(tmp_path)}
    cmd = [sys.executable, '-m', 'mi_splat', '--variant', VARIANT, 'reference',
           str(SCENES / 'cornell_box.xml'), '--res', '16', '--spp', '64',
           '-o', str(tmp_path / 'ref.exr')]
    for _ in range(2):
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300,
                              env={**os.environ, **env})
        assert proc.returncode == 0, proc.stderr
    cached = sorted((tmp_path / 'references').glob('cornell_box_16_path3_64spp_*.exr'))
    # two independent halves, rendered once and reused by the second run
    assert [p.name[-6:] for p in cached] == ['_a.exr', '_b.exr']
    assert (tmp_path / 'ref.exr').exists()
