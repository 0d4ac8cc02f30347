"""The integrator behaves like a built-in Mitsuba plugin."""

import subprocess
import sys

import mitsuba as mi
import numpy as np
import pytest

from conftest import RayCounter, ROOT, SCENES, VARIANT, cornell, relmse, splat_integrator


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
    """The plugin's docstring is a Mitsuba parameter table of the documented
    parameters (those of test_settings.README_DEFAULTS) and no internal
    setting."""
    from test_settings import README_DEFAULTS
    doc = type(splat_integrator()).__doc__
    assert '.. pluginparameters::' in doc
    for name in README_DEFAULTS:
        assert f'* - {name}\n' in doc, name
    assert doc.count('(Default:') == len(README_DEFAULTS)
    assert '* - min_radius\n' not in doc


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
    seconds = st['seconds']
    from mi_splat.pipeline import StageTimer
    assert set(seconds) == set(StageTimer.STAGES) | {'total', 'other'}
    # the stages ran (each synchronised at its end) and, with the time
    # between them, add up to the total
    assert all(seconds[k] > 0 for k in ('gbuffer', 'records', 'splat', 'direct', 'compose',
                                        'develop'))
    staged = sum(seconds[k] for k in StageTimer.STAGES)
    assert staged <= seconds['total'] * (1 + 1e-6)
    # the kernel log: every kernel launched in the render, per stage; the
    # same render again compiles nothing
    jit = st['jit']
    assert jit['launches'] > 0 and jit['compiled'] + jit['cached'] + jit['disk'] > 0
    assert jit['stages']['pick']['host_reads'] >= st['passes']
    assert jit['stages']['records']['launches'] > 0
    integ.clear_cache()
    mi.render(scene, integrator=integ, spp=1)
    assert integ.stats['jit']['compiled'] == 0 and integ.stats['jit']['launches'] > 0
    integ.clear_cache()
    with RayCounter() as cast:          # (its atomics make other kernels)
        mi.render(scene, integrator=integ, spp=1)
    # rays: those planned, a shadow ray for every light sample; the scene's
    # ray calls cast fewer where a sample has no light to test (points on
    # the area light itself: 1-3% of the Cornell box's)
    assert cast.rays <= integ.stats['rays'] <= 1.05 * cast.rays
    untimed = splat_integrator(hemisphere_samples=32, stage_timing=False)
    mi.render(scene, integrator=untimed, spp=1)
    assert untimed.stats['seconds']['total'] > 0 and untimed.stats['records'] == st['records']


def test_layers_are_aovs(tmp_path):
    """With ``aovs`` the layers come out through the film as Mitsuba's own
    AOVs do: mi.render returns RGB and the AOVs, the film's bitmap names
    them, Mitsuba's Bitmap.write writes them; they equal render_layers."""
    scene = cornell(24)
    integ = splat_integrator(hemisphere_samples=32, aovs='direct,indirect,weight,records')
    assert integ.aov_names() == ['direct.R', 'direct.G', 'direct.B', 'indirect.R',
                                 'indirect.G', 'indirect.B', 'weight', 'records']
    img = np.array(mi.render(scene, integrator=integ, spp=2, seed=4))
    assert img.shape == (24, 24, 3 + 8)
    np.testing.assert_allclose(img[..., :3], img[..., 3:6] + img[..., 6:9], rtol=1e-4,
                               atol=1e-6)
    assert 0 < img[..., 10].sum() <= len(integ.cache)
    bitmap = scene.sensors()[0].film().bitmap()
    fields = [bitmap.struct_()[i].name for i in range(bitmap.channel_count())]
    assert fields == ['R', 'G', 'B'] + integ.aov_names()
    from mi_splat.io import read_exr
    bitmap.write(str(tmp_path / 'layers.exr'))
    ch = read_exr(tmp_path / 'layers.exr')
    np.testing.assert_allclose(ch['indirect.G'], img[..., 7], rtol=1e-6)
    integ.clear_cache()
    layers = integ.render_layers(scene, spp=2, seed=4)
    np.testing.assert_allclose(img[..., :3], layers['rgb'], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(img[..., 9], layers['weight'][..., 0], rtol=1e-5)
    plain = np.array(mi.render(scene, integrator=splat_integrator(hemisphere_samples=32),
                               spp=2, seed=4))
    np.testing.assert_allclose(plain, img[..., :3], rtol=1e-5, atol=1e-7)


def test_unknown_aov_is_rejected():
    with pytest.raises(Exception, match="'aovs' must list distinct names"):
        splat_integrator(aovs='direct,depth')


@pytest.mark.parametrize('how', ['render', 'budget_calls'])
def test_a_rendered_scene_is_freed(how):
    """A scene owns its integrator: the integrator must not keep the scene
    after a render (a reference cycle through C++ that Python's collector
    cannot break would leak the whole scene, every render). A Python BSDF
    of the scene (``phong``) dies with it, as it does under ``path``."""
    import gc
    import weakref
    scene = mi.load_dict({
        'type': 'scene', 'integrator': {'type': 'radiance_cache_splat'},
        'floor': {'type': 'rectangle', 'bsdf': {'type': 'phong'}},
        'lamp': {'type': 'point', 'position': [0, 0, 2]},
        'sensor': {'type': 'perspective', 'film': {'type': 'hdrfilm', 'width': 8, 'height': 8},
                   'to_world': mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0],
                                                              up=[0, 1, 0])}})
    alive = weakref.ref(scene.shapes()[0].bsdf())
    mi.render(scene, spp=1)
    if how == 'budget_calls':
        integ = scene.integrator()
        rich = integ.recompute_records(scene, 64)
        integ.use_cache(scene, *rich)
        mi.render(scene, spp=1)
        del integ, rich
    del scene
    gc.collect()
    assert alive() is None
