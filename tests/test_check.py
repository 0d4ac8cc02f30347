"""``python -m mi_splat check``: a folder of scenes through the splat and
path at equal time, as a user runs it on their own library."""

import json
import os
import subprocess
import sys

from conftest import ROOT, SCENES, VARIANT

NO_SENSOR = """<scene version="3.0.0">
    <shape type="sphere"/>
</scene>
"""
BROKEN = """<scene version="3.0.0">
    <shape type="nosuchshape"/>
"""


def test_check_command(tmp_path):
    """The Cornell box is rendered and scored (brightness against path's
    reference, both integrators' errors, a contact sheet, the index); a
    file that does not parse and a scene without a sensor are listed with
    their reasons; files that are not scenes are skipped; stdout is the
    JSON alone (Mitsuba's log goes to stderr)."""
    lib = tmp_path / 'library'
    lib.mkdir()
    (lib / 'no_sensor.xml').write_text(NO_SENSOR)
    (lib / 'broken.xml').write_text(BROKEN)
    (lib / 'notes.xml').write_text('<notes>not a scene</notes>\n')
    out = tmp_path / 'out'
    proc = subprocess.run(
        [sys.executable, '-m', 'mi_splat', '--variant', VARIANT, 'check',
         str(SCENES / 'cornell_box.xml'), str(lib), '--res', '32', '--spp', '4',
         '--ref-spp', '64', '-o', str(out), '--json'],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
        env={**os.environ, 'MI_SPLAT_CACHE': str(tmp_path / 'cache')})
    assert proc.returncode == 0, proc.stderr
    rows = {os.path.basename(r['scene']): r for r in json.loads(proc.stdout)}
    assert set(rows) == {'cornell_box.xml', 'no_sensor.xml', 'broken.xml'}
    box = rows['cornell_box.xml']
    assert box['status'] == 'ok' and abs(box['brightness'] - 1) < 0.1
    assert box['relmse'] > 0 and box['path_relmse'] > 0 and box['path_spp'] >= 1
    assert box['verdict'] in ('splat', 'path') and box['records'] > 0
    assert rows['no_sensor.xml']['status'] == 'refused' and 'sensor' in rows['no_sensor.xml']['reason']
    assert rows['broken.xml']['status'] == 'refused' and rows['broken.xml']['reason']
    assert (out / 'cornell_box.png').stat().st_size > 500
    index = (out / 'index.md').read_text()
    assert 'cornell_box' in index and 'broken.xml' in index and 'no_sensor.xml' in index
