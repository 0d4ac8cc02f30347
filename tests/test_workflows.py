"""The integrator in Mitsuba's workflows, not only in one ``mi.render``: scene
edits through ``mi.traverse``, nesting, seeds, gradients, films, and the
global state a render leaves behind (docs/decisions/scene-edits.md,
docs/decisions/workflows.md)."""

import gc
import subprocess
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from conftest import ROOT, VARIANT, relmse, splat_integrator

RES, SPP = 64, 16
T = mi.Transform4f


def box(res=RES, pixel_format='rgb'):
    d = mi.cornell_box()
    d['sensor']['film'].update(width=res, height=res, rfilter={'type': 'box'},
                               pixel_format=pixel_format)
    return d


def sky(res=RES, pixel_format='rgb'):
    """A sphere on a floor under a constant environment, and nothing else."""
    s = mi.ScalarTransform4f
    return {'type': 'scene',
            'floor': {'type': 'rectangle', 'to_world': s().rotate([1, 0, 0], -90).scale(3),
                      'bsdf': {'type': 'diffuse'}},
            'ball': {'type': 'sphere', 'center': [0, 0.5, 0], 'radius': 0.5,
                     'bsdf': {'type': 'diffuse', 'reflectance': {'type': 'rgb',
                                                                 'value': [0.7, 0.4, 0.3]}}},
            'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': 1.0}},
            'sensor': {'type': 'perspective', 'fov': 45,
                       'to_world': s().look_at(origin=[0, 1.5, 4], target=[0, 0.4, 0],
                                               up=[0, 1, 0]),
                       'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                                'rfilter': {'type': 'box'}, 'pixel_format': pixel_format}}}


def jit_flags():
    return {f: dr.flag(f) for f in dr.JitFlag.__members__.values()}


def render(integ, scene, seed, spp=SPP):
    return np.array(mi.render(scene, integrator=integ, spp=spp, seed=seed))


# =============================================================================
#                                 Scene edits
# =============================================================================

EDITS = {
    'light x3': (box, 'light.emitter.radiance.value', lambda v: v * 3),
    'environment x2': (sky, 'sky.radiance.value', lambda v: v * 2),
    'white albedo x0.5': (box, 'white.reflectance.value', lambda v: v * 0.5),
    'red albedo x0.2': (box, 'red.reflectance.value', lambda v: v * 0.2),
    'red wall moved': (box, 'red-wall.to_world', lambda v: T().translate([0.4, 0, 0]) @ v),
    'camera moved': (box, 'sensor.to_world', lambda v: T().translate([0.15, 0.1, 0]) @ v),
}


@pytest.mark.parametrize('edit', list(EDITS))
def test_an_edit_is_seen_by_the_next_render(edit):
    """The same integrator's render after an edit through ``mi.traverse`` +
    ``params.update()`` matches a fresh integrator's render of the edited
    scene within the noise between two fresh renders (the bar: mean within
    1%, relMSE at most 1.5x the fresh renders'); the records are made anew
    unless only the camera moved, and ``stats['reuse']`` says why."""
    make, key, change = EDITS[edit]
    scene = mi.load_dict(make())
    integ = splat_integrator()
    render(integ, scene, seed=0)
    assert integ.stats['reuse']['kept'] is False        # (the first render)
    params = mi.traverse(scene)
    params[key] = change(params[key])
    params.update()
    again = render(integ, scene, seed=1)
    reuse = integ.stats['reuse']
    fresh, other = (render(splat_integrator(), scene, seed=s) for s in (1, 2))
    assert again.mean() == pytest.approx(fresh.mean(), rel=0.01), edit
    assert relmse(again, fresh) <= 1.5 * relmse(other, fresh), edit
    assert reuse['kept'] == (edit == 'camera moved') and reuse['edited'] == [key], reuse
    assert key in reuse['reason']


def test_an_unedited_scene_keeps_its_records():
    scene = mi.load_dict(box(32))
    integ = splat_integrator()
    render(integ, scene, seed=0)
    records = len(integ.cache)
    render(integ, scene, seed=0)        # (the same samples: every one covered)
    assert integ.stats['reuse'] == {'kept': True, 'edited': [],
                                    'reason': 'no parameter of the scene was edited'}
    assert integ.stats['new_records'] == 0 and len(integ.cache) == records


def test_an_in_place_write_is_an_edit():
    """An array of the scene written in place (``dr.scatter``, which
    ``params.update()`` needs ``set_dirty`` for) is seen too."""
    scene = mi.load_dict(box(32))
    integ = splat_integrator()
    render(integ, scene, seed=0)
    params = mi.traverse(scene)
    value = params['white.reflectance.value']
    dr.scatter(value.x, 0.1, 0)
    params.set_dirty('white.reflectance.value')
    params.update()
    render(integ, scene, seed=1)
    assert integ.stats['reuse']['edited'] == ['white.reflectance.value']


def test_two_scenes_rendered_in_turn():
    """One integrator rendering two scenes in turn renders each as a fresh
    integrator does: records belong to one scene."""
    a, b = mi.load_dict(box(32)), mi.load_dict(sky(32))
    integ = splat_integrator()
    for scene in (a, b):
        render(integ, scene, seed=0)
    again = render(integ, a, seed=1)
    assert integ.stats['reuse']['kept'] is False and 'another scene' in \
        integ.stats['reuse']['reason']
    fresh, other = (render(splat_integrator(), a, seed=s) for s in (1, 2))
    assert relmse(again, fresh) <= 1.5 * relmse(other, fresh)


# =============================================================================
#                         Where Mitsuba puts an integrator
# =============================================================================

@pytest.mark.parametrize('outer', ['aov', 'moment'])
def test_nesting_is_refused_at_load(outer):
    """``aov`` and ``moment`` ask their nested integrators for ``sample()``
    ray by ray: refused when they are loaded, in one line that says what
    to use instead."""
    extra = {'aovs': 'nn:sh_normal'} if outer == 'aov' else {}
    with pytest.raises(RuntimeError, match="cannot be nested.*'aovs' parameter"):
        mi.load_dict({'type': outer, **extra, 'img': {'type': 'radiance_cache_splat'}})
    xml = (f'<integrator version="3.0.0" type="{outer}">'
           + ''.join(f'<string name="{k}" value="{v}"/>' for k, v in extra.items())
           + '<integrator type="radiance_cache_splat"/></integrator>')
    with pytest.raises(RuntimeError, match='cannot be nested'):
        mi.load_string(xml)


@pytest.mark.parametrize('outer', ['aov', 'moment'])
def test_nesting_an_integrator_loaded_before_is_refused_before_any_work(outer):
    scene = mi.load_dict(box(16))
    integ = splat_integrator()
    extra = {'aovs': 'nn:sh_normal'} if outer == 'aov' else {}
    nest = mi.load_dict({'type': outer, **extra, 'img': integ})
    with pytest.raises(RuntimeError) as e:
        mi.render(scene, integrator=nest, spp=1)
    assert 'cannot be nested' in str(e.value.__cause__)
    assert len(integ.cache) == 0


def test_the_integrator_alone_still_answers_aov_names():
    integ = splat_integrator(aovs='direct,weight')
    assert integ.aov_names() == ['direct.R', 'direct.G', 'direct.B', 'weight']


SEEDS = [lambda: 5, lambda: np.uint32(5), lambda: mi.UInt32(5),
         lambda: dr.opaque(mi.UInt32, 5)]


def test_any_seed_mitsuba_passes():
    """A Python or NumPy int, a literal or opaque ``mi.UInt32``: the same
    render; seeds up to 2^32 - 1; anything else a clear error."""
    scene = mi.load_dict(box(16))
    images = [render(splat_integrator(), scene, seed=make(), spp=2) for make in SEEDS]
    for img in images[1:]:
        np.testing.assert_allclose(img, images[0], rtol=1e-5, atol=1e-6)
    assert np.all(np.isfinite(render(splat_integrator(), scene, seed=2**32 - 1, spp=1)))
    integ = splat_integrator()
    for bad in (-1, 2**32, 1.5, mi.UInt32([1, 2])):
        with pytest.raises(ValueError, match='seed'):
            integ.render(scene, seed=bad, spp=1)


def test_gradients_are_refused_before_any_work():
    """``mi.render`` with parameters whose gradients are enabled asks for
    gradients: one line naming ``prb``, before any record is made; so do
    ``render_forward`` and ``render_backward``.  A plain render of the same
    scene still works."""
    scene = mi.load_dict(box(16))
    params = mi.traverse(scene)
    dr.enable_grad(params['white.reflectance.value'])
    params.update()
    integ = splat_integrator()
    with pytest.raises(RuntimeError) as e:
        mi.render(scene, params, integrator=integ, spp=1)
    assert "not differentiable" in str(e.value.__cause__) and "'prb'" in str(e.value.__cause__)
    assert len(integ.cache) == 0
    for call in (lambda: integ.render_forward(scene, params),
                 lambda: integ.render_backward(scene, params, mi.TensorXf(0.0))):
        with pytest.raises(NotImplementedError, match='prb'):
            call()
    img = np.array(mi.render(scene, integrator=integ, spp=1))
    assert np.all(np.isfinite(img)) and img.mean() > 0


# =============================================================================
#                                   Films
# =============================================================================

@pytest.mark.parametrize('make', [sky, box], ids=['environment', 'closed box'])
def test_alpha_follows_paths_convention(make):
    """With an environment every camera ray counts as opaque (``path``'s
    alpha is 1 everywhere); without one, rays that escape are transparent."""
    scene = mi.load_dict(make(32, 'rgba'))
    img = render(splat_integrator(), scene, seed=0, spp=4)
    ref = render(mi.load_dict({'type': 'path', 'max_depth': 3}), scene, seed=0, spp=4)
    assert img.shape == ref.shape == (32, 32, 4)
    assert img[..., 3].mean() == pytest.approx(ref[..., 3].mean(), rel=0.01)


def test_alpha_where_rays_escape_into_nothing():
    d = sky(32, 'rgba')
    del d['sky']
    d['lamp'] = {'type': 'point', 'position': [1, 3, 2], 'intensity': {'type': 'rgb',
                                                                         'value': 10.0}}
    scene = mi.load_dict(d)
    img = render(splat_integrator(), scene, seed=0, spp=4)
    ref = render(mi.load_dict({'type': 'path', 'max_depth': 3}), scene, seed=0, spp=4)
    assert 0.2 < ref[..., 3].mean() < 0.9
    assert np.abs(img[..., 3] - ref[..., 3]).mean() < 0.02


@pytest.mark.parametrize('fmt', ['luminance', 'luminance_alpha', 'rgb', 'rgba', 'xyz',
                                 'xyza'])
def test_every_pixel_format(fmt):
    """Every ``pixel_format`` of ``hdrfilm`` comes out as ``path`` writes it:
    the same channels, the same values within noise."""
    scene = mi.load_dict(box(24, fmt))
    img = render(splat_integrator(), scene, seed=0, spp=16)
    ref = render(mi.load_dict({'type': 'path', 'max_depth': 3}), scene, seed=1, spp=256)
    assert img.shape == ref.shape
    np.testing.assert_allclose(img.mean((0, 1)), ref.mean((0, 1)), rtol=0.03)


def test_a_spectral_film_is_refused_with_the_reason():
    """``specfilm`` (spectral bands) does not load in RGB variants, the only
    ones the integrator serves: Mitsuba refuses it at load, saying so."""
    d = box(16)
    d['sensor']['film'] = {'type': 'specfilm', 'width': 16, 'height': 16,
                           'band': {'type': 'spectrum', 'value': [(400, 1.0), (700, 1.0)]}}
    with pytest.raises(RuntimeError, match='spectral simulation'):
        mi.load_dict(d)


def test_mono_and_spectral_variants_are_refused_with_the_reason():
    code = ('import mitsuba as mi\n'
            'for v in ("llvm_ad_mono", "llvm_ad_spectral"):\n'
            '    if v not in mi.variants(): continue\n'
            '    mi.set_variant(v)\n'
            '    import mi_splat\n'
            '    try:\n'
            '        mi.load_dict({"type": "radiance_cache_splat"})\n'
            '    except RuntimeError as e:\n'
            '        assert "RGB variant" in str(e), e\n'
            '        print(v, "refused")\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert 'llvm_ad_mono refused' in out.stdout


# =============================================================================
#                               Global state
# =============================================================================

def test_renders_leave_the_global_state_as_they_found_it():
    """After 10 renders (and one interrupted): Python's collector, Dr.Jit's
    thread count and flags, and a caller's own kernel history (with the
    render's kernels after it) are as they were."""
    scene = mi.load_dict(box(16))
    integ = splat_integrator()
    flags, threads, collecting = jit_flags(), dr.thread_count(), gc.isenabled()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        mine = dr.arange(mi.Float, 1237) * 3.0
        dr.eval(mine)
        for seed in range(10):
            mi.render(scene, integrator=integ, spp=1, seed=seed)
        history = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert any(h.get('size') == 1237 for h in history[:3])
    assert len(history) > 10 and integ.stats['jit']['history'] == 'caller'
    assert (jit_flags(), dr.thread_count(), gc.isenabled()) == (flags, threads, collecting)
    mi.render(scene, integrator=integ, spp=1, seed=11)
    assert integ.stats['jit']['history'] == 'own' and integ.stats['jit']['launches'] > 0


def test_an_interrupted_render_restores_the_state(monkeypatch):
    from mi_splat import pipeline

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    scene = mi.load_dict(box(16))
    integ = splat_integrator()
    monkeypatch.setattr(pipeline, 'render_samples', interrupted)
    monkeypatch.setattr('mi_splat.integrator.render_samples', interrupted)
    flags, collecting = jit_flags(), gc.isenabled()
    with pytest.raises(KeyboardInterrupt):
        integ.render(scene, spp=1)
    assert (jit_flags(), gc.isenabled()) == (flags, collecting)


def test_importing_changes_no_global_state():
    code = (f'import gc, drjit as dr, mitsuba as mi\n'
            f'mi.set_variant({VARIANT!r})\n'
            f'dr.set_thread_count(1)\n'
            f'state = lambda: ([dr.flag(f) for f in dr.JitFlag.__members__.values()],\n'
            f'                 dr.thread_count(), gc.isenabled())\n'
            f'before = state()\n'
            f'import mi_splat\n'
            f'assert state() == before, (state(), before)\n'
            f'print("ok")\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.stdout.strip() == 'ok', out.stderr
