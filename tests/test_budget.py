"""The error budget (mi_splat.evaluation.budget) and the references' noise."""

import json
import os
import subprocess
import sys

import mitsuba as mi
import numpy as np
import pytest

from conftest import ROOT, SCENES, VARIANT, cornell

from mi_splat.evaluation.budget import PARTS, measure
from mi_splat.reference import Reference, noise_relmse, reference


def test_reference_noise_of_two_halves():
    """The noise of the mean of two independent halves, as relMSE, is
    E[(a - b)^2] / 4 over the metric's denominator: for halves with noise of
    standard deviation s around a constant c, s^2 / 2 / (c^2 + eps)."""
    rng = np.random.default_rng(1)
    c, s = 0.5, 0.05
    a = c + s * rng.standard_normal((256, 256, 3))
    b = c + s * rng.standard_normal((256, 256, 3))
    expected = s ** 2 / 2 / (c ** 2 + 1e-2)
    assert noise_relmse(a, b) == pytest.approx(expected, rel=0.02)
    ref = Reference(a.astype(np.float32), b.astype(np.float32), 64)
    assert np.allclose(ref.image, 0.5 * (a + b), atol=1e-6)
    assert ref.noise() == pytest.approx(expected, rel=0.02)


@pytest.fixture(scope='module')
def cornell_reference(tmp_path_factory):
    cache = tmp_path_factory.mktemp('references')
    return reference(SCENES / 'cornell_box.xml', 32, spp=1024, cache_dir=cache,
                     show_progress=False)


def budget(ref, **params):
    scene = cornell(32)
    return measure(scene, {**scene.integrator().parameters(), **params}, ref, spp=4)


def test_parts_add_up_and_measure_what_they_say(cornell_reference):
    """Fewer emitter samples raise the direct part and fewer rays per record
    the records part, each much more than the other parts move.  (The parts
    sum to the render's relMSE by their definition: differences of
    controlled re-renders.)"""
    few_light = budget(cornell_reference, emitter_samples=1, hemisphere_samples=1024)
    many_light = budget(cornell_reference, emitter_samples=16, hemisphere_samples=1024)
    few_rays = budget(cornell_reference, emitter_samples=16, hemisphere_samples=32)
    for b in (few_light, many_light, few_rays):
        assert set(b.parts) == set(PARTS)
        assert b.seconds['render'] > 0 and b.info['records'] > 0
    assert few_light.parts['direct'] > 4 * many_light.parts['direct']
    assert few_light.parts['direct'] > 0
    assert few_rays.parts['records'] > 4 * many_light.parts['records']
    assert few_rays.parts['records'] > 0


def test_exact_lights_have_no_direct_noise(tmp_path):
    """With only delta lights (exact) the direct part is zero: raising the
    light samples changes nothing."""
    scene_file = SCENES / 'sponza.xml'
    ref = reference(scene_file, 24, spp=64, cache_dir=tmp_path, show_progress=False)
    scene = mi.load_file(str(scene_file), res=24)
    b = measure(scene, {**scene.integrator().parameters(), 'hemisphere_samples': 64}, ref, 1)
    assert abs(b.parts['direct']) < 1e-6 * b.total
    assert {l['route'] for l in b.info['lights']} == {'exact'}


def test_budget_command_prints_json(tmp_path):
    env = {**os.environ, 'MI_SPLAT_CACHE': str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, '-m', 'mi_splat', '--variant', VARIANT, 'budget',
         str(SCENES / 'cornell_box.xml'), '--res', '16', '--spp', '1', '--ref-spp', '64',
         '--json'], capture_output=True, text=True, cwd=ROOT, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out['parts']) == set(PARTS)
    assert sum(out['parts'].values()) == pytest.approx(out['total'], rel=1e-9)
    for stage in ('gbuffer', 'records', 'splat', 'direct', 'total'):
        assert stage in out['seconds']


def test_reference_key_follows_what_path_renders(tmp_path):
    """The key of a cached reference ignores comments, the <integrator>
    element and the defaults only it uses, and follows everything else."""
    from mi_splat.reference import reference_key
    base = (SCENES / 'sponza_sun_sky.xml').read_text()
    variants = {
        'same': base.replace('<default name="accuracy" value="0.1"/>',
                             '<default name="accuracy" value="0.3"/>\n<!-- a note -->'),
        'other_sky': base.replace('<default name="sky" value="2.0"/>',
                                  '<default name="sky" value="3.0"/>'),
    }
    keys = {}
    for name, text in {'base': base, **variants}.items():
        path = tmp_path / name / 'sponza_sun_sky.xml'
        path.parent.mkdir()
        path.write_text(text)
        keys[name] = reference_key(path, 64, 256, 3)
    assert keys['same'] == keys['base'] and keys['other_sky'] != keys['base']
