"""The integrator behaves like a built-in Mitsuba plugin."""

import subprocess
import sys

import mitsuba as mi
import numpy as np
import pytest

from conftest import ROOT, SCENES, VARIANT, cornell, relmse, splat_integrator


def run_python(code):
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_load_dict_and_render_shape():
    scene = cornell(24)
    integ = splat_integrator(hemisphere_samples=32)
    img = mi.render(scene, integrator=integ, spp=2)
    assert isinstance(img, mi.TensorXf) and img.shape == (24, 24, 3)
    assert type(integ).__name__ == 'RadianceCacheSplatIntegrator'


def test_xml_scene_names_the_integrator():
    scene = mi.load_file(str(SCENES / 'cornell_box.xml'), res=20, spp=2)
    integ = scene.integrator()
    assert type(integ).__name__ == 'RadianceCacheSplatIntegrator'
    assert integ.accuracy == pytest.approx(0.15)
    img = mi.render(scene)
    assert img.shape == (20, 20, 3)
    assert integ.render(scene).shape == (20, 20, 3)  # direct call, int sensor


def test_variant_set_after_import():
    out = run_python(
        "import mitsuba as mi, mi_splat\n"
        f"mi.set_variant('{VARIANT}')\n"
        "i = mi.load_dict({'type': 'radiance_cache_splat', 'accuracy': 0.2})\n"
        "print(type(i).__name__, i.accuracy)\n")
    assert out.returncode == 0, out.stderr
    assert 'RadianceCacheSplatIntegrator 0.2' in out.stdout


def test_scalar_variant_gets_clear_error_and_switching_back_works():
    out = run_python(
        "import mitsuba as mi\n"
        "mi.set_variant('scalar_rgb')\n"
        "import mi_splat\n"
        "try:\n"
        "    mi.load_dict({'type': 'radiance_cache_splat'})\n"
        "except Exception as e:\n"
        "    print('ERROR', e)\n"
        f"mi.set_variant('{VARIANT}')\n"
        "i = mi.load_dict({'type': 'radiance_cache_splat'})\n"
        "print(isinstance(i, mi.SamplingIntegrator))\n")
    assert out.returncode == 0, out.stderr
    assert 'ERROR' in out.stdout and 'JIT variant' in out.stdout
    assert out.stdout.strip().endswith('True')


def test_docstring_has_parameter_table():
    doc = type(splat_integrator()).__doc__
    assert '.. pluginparameters::' in doc
    for name in ('accuracy', 'max_depth', 'hemisphere_samples', 'min_radius', 'max_radius',
                 'gradients', 'direct_light', 'emitter_samples', 'bsdf_samples', 'hide_emitters',
                 'max_records', 'max_passes', 'placement'):
        assert f'* - {name}' in doc, name


@pytest.mark.parametrize('hide', [False, True])
def test_direct_light_and_filter_match_mitsuba_direct(hide):
    """With max_depth=2 the integrator is a direct-light renderer: it must
    match Mitsuba's own `direct` integrator, here on mi.cornell_box(), whose
    film uses a Gaussian reconstruction filter (honoured by both)."""
    d = mi.cornell_box()
    d['sensor']['film']['width'] = d['sensor']['film']['height'] = 32
    scene = mi.load_dict(d)
    ours = splat_integrator(max_depth=2, emitter_samples=4, bsdf_samples=4, hide_emitters=hide)
    theirs = mi.load_dict({'type': 'direct', 'emitter_samples': 4, 'bsdf_samples': 4,
                           'hide_emitters': hide})
    a = np.array(mi.render(scene, integrator=ours, spp=256, seed=1))
    b = np.array(mi.render(scene, integrator=theirs, spp=256, seed=2))
    assert relmse(a, b) < 2e-3
    light = b.max(axis=2) > 5
    # (the mean over the few light pixels varies by 1% from seed to seed)
    assert abs(a[~light].mean() - b[~light].mean()) < 0.01 * b[~light].mean()
    if hide:
        assert not np.any(light) and a.max() < 5
    else:
        assert np.any(light) and np.all(a[light].max(axis=1) > 5)


def test_stats_and_timings():
    scene = cornell(32)
    integ = splat_integrator(hemisphere_samples=32)
    mi.render(scene, integrator=integ, spp=1)
    st = integ.stats
    for key in ('records', 'new_records', 'passes', 'rays'):
        assert isinstance(st[key], int) and st[key] > 0
    for key in ('gbuffer', 'records', 'splat', 'direct', 'total'):
        assert st['seconds'][key] >= 0
    assert st['seconds']['total'] >= st['seconds']['records']
