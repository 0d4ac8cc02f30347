"""`python -m mi_splat render` writes a multi-channel EXR, a PNG and stats."""

import subprocess
import sys

import numpy as np

from conftest import ROOT, SCENES, VARIANT
from mi_splat.io import read_exr


def test_render_command(tmp_path):
    out = tmp_path / 'cornell.exr'
    records = tmp_path / 'records.npz'
    proc = subprocess.run(
        [sys.executable, '-m', 'mi_splat', '--variant', VARIANT, 'render',
         str(SCENES / 'cornell_box.xml'), '-o', str(out), '--res', '24', '--spp', '2',
         '--accuracy', '0.3', '--hemisphere-samples', '32', '--records', str(records)],
        capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert '"records"' in proc.stdout and '"seconds"' in proc.stdout
    assert 'accuracy 0.3' in proc.stdout
    ch = read_exr(out)
    for name in ('R', 'G', 'B', 'direct.R', 'indirect.G', 'irradiance.B', 'weight', 'records'):
        assert name in ch and ch[name].shape == (24, 24), name
    rgb = np.stack([ch['R'], ch['G'], ch['B']], -1)
    parts = np.stack([ch['direct.R'] + ch['indirect.R'], ch['direct.G'] + ch['indirect.G'],
                      ch['direct.B'] + ch['indirect.B']], -1)
    np.testing.assert_allclose(rgb, parts, rtol=1e-4, atol=1e-6)
    assert ch['records'].sum() > 0 and np.mean(ch['weight'] > 0) > 0.95
    assert (tmp_path / 'cornell.png').stat().st_size > 0
    assert np.load(records)['p'].shape[1] == 3


def test_render_command_reports_bad_scene(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'mi_splat', '--variant', VARIANT, 'render',
         str(tmp_path / 'missing.xml'), '-o', str(tmp_path / 'x.exr')],
        capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode != 0
    assert 'missing.xml' in proc.stderr


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, '-m', 'mi_splat', *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_cli_rejects_bad_input_in_one_line(tmp_path):
    broken = tmp_path / 'broken.xml'
    broken.write_text('<scene version="3.0.0"><shape type="nosuchshape"/></scene>')
    proc = _cli('--variant', VARIANT, 'render', str(broken), '-o', str(tmp_path / 'x.exr'))
    assert proc.returncode == 1 and proc.stderr.startswith('error: ')
    assert len(proc.stderr.strip().splitlines()) == 1 and 'nosuchshape' in proc.stderr
    not_a_folder = tmp_path / 'file.txt'     # (unwritable even for root)
    not_a_folder.write_text('')
    proc = _cli('--variant', VARIANT, 'render', str(SCENES / 'cornell_box.xml'),
                '-o', str(not_a_folder / 'x.exr'))
    assert proc.returncode == 2 and 'cannot write' in proc.stderr
    proc = _cli('--variant', 'scalar_rgb', 'render', str(SCENES / 'cornell_box.xml'), '-o',
                str(tmp_path / 'x.exr'))
    assert proc.returncode == 2 and 'JIT variant' in proc.stderr
