"""Bad input: clear errors at load time; degenerate scenes render without
NaN, Inf or crashes."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, splat_integrator

BAD = [
    ('accuracy', 0.0), ('accuracy', -0.1), ('accuracy', 1.5), ('accuracy', 'high'),
    ('accuracy', float('nan')), ('max_depth', 0), ('max_depth', -2),
    ('hemisphere_samples', 0), ('hemisphere_samples', 4), ('min_radius', 0.0),
    ('min_radius', -1.0), ('min_radius', 'big'), ('max_radius', 0.0), ('emitter_samples', -1),
    ('bsdf_samples', -3), ('max_records', 0), ('max_passes', 0),
    ('placement', 'random'), ('gradients', 'yes'), ('direct_light', 'shadowmap'),
    ('direct_supersampling', 0), ('direct_supersampling', 65), ('direct_supersampling', 1.5),
    ('direct_refine', -1e-3), ('direct_refine', float('inf')), ('grazing_bound', -1.0),
]


@pytest.mark.parametrize('name, value', BAD, ids=[f'{n}={v!r}' for n, v in BAD])
def test_invalid_parameter_is_rejected_at_load_time(name, value):
    with pytest.raises(Exception, match=f"radiance_cache_splat: '{name}'"):
        splat_integrator(**{name: value})


def test_wrong_type_for_base_class_parameter_is_rejected():
    # hide_emitters is read (and type-checked) by Mitsuba's SamplingIntegrator too
    with pytest.raises(Exception, match='"hide_emitters" has the wrong type'):
        splat_integrator(hide_emitters=1)


def test_both_direct_strategies_off_is_rejected():
    with pytest.raises(Exception, match='cannot both be 0'):
        splat_integrator(emitter_samples=0, bsdf_samples=0)


def test_unknown_parameter_is_rejected():
    with pytest.raises(Exception, match="unknown parameter 'acuracy'"):
        splat_integrator(acuracy=0.1)


def test_integer_for_float_parameter_is_accepted():
    integ = splat_integrator(accuracy=1, min_radius=3, max_radius=30)
    assert integ.accuracy == 1.0 and isinstance(integ.accuracy, float)
    assert integ.settings.max_radius == 30.0 and isinstance(integ.settings.max_radius, float)


def test_scene_without_emitters_is_black():
    d = mi.cornell_box()
    del d['light']
    d['sensor']['film'].update(width=24, height=24)
    scene = mi.load_dict(d)
    integ = splat_integrator(hemisphere_samples=32)
    img = np.array(mi.render(scene, integrator=integ, spp=2))
    assert np.all(img == 0)
    assert len(integ.cache) > 0 and np.all(integ.cache.to_numpy()['E'] == 0)


def test_scene_without_shapes():
    scene = mi.load_dict({'type': 'scene',
                          'sky': {'type': 'constant'},
                          'sensor': {'type': 'perspective',
                                     'film': {'type': 'hdrfilm', 'width': 8, 'height': 8}}})
    integ = splat_integrator()
    img = np.array(mi.render(scene, integrator=integ, spp=1))
    assert np.allclose(img, 1.0) and len(integ.cache) == 0


def test_no_nan_or_inf_in_any_layer():
    scene = cornell(40)
    integ = splat_integrator(hemisphere_samples=64, accuracy=0.1)
    layers = integ.render_layers(scene, spp=2)
    for name, img in layers.items():
        assert np.all(np.isfinite(img)), name
        assert img.min() >= 0 or name == 'normal', name
    norm = np.linalg.norm(layers['normal'], axis=-1)     # (pixel means of unit normals)
    assert norm.max() < 1.001 and np.median(norm[layers['albedo'].max(-1) > 0]) > 0.999
    for name, arr in integ.cache.to_numpy().items():
        if name == 'near':        # sector_bound's reaches: inf where nothing was met
            assert np.all(arr > 0) and np.isinf(arr).any() and np.isfinite(arr).any()
        else:
            assert np.all(np.isfinite(arr)), name


@pytest.mark.parametrize('what', ['text', 'one_array', 'missing', 'shape', 'nan'])
def test_bad_cache_file_is_rejected_with_its_reason(tmp_path, what):
    from mi_splat import RecordCache
    path = tmp_path / 'bad.npz'
    arrays = {'p': np.zeros((2, 3)), 'n': np.zeros((2, 3)), 'E': np.zeros((2, 3)),
              'R': np.ones(2), 'grad_r': np.zeros((2, 3, 3)), 'grad_t': np.zeros((2, 3, 3))}
    if what == 'text':
        path.write_text('not a cache')
        reason = 'not a record cache'
    elif what == 'one_array':
        path = tmp_path / 'bad.npy'
        np.save(path, np.zeros(3))
        reason = 'not an .npz archive'
    else:
        if what == 'missing':
            del arrays['E']
            reason = "missing arrays \\['E'\\]"
        elif what == 'shape':
            arrays['grad_t'] = np.zeros((2, 3))
            reason = "'grad_t' has shape"
        else:
            arrays['E'][1, 0] = np.nan
            reason = "'E' has non-finite values"
        np.savez(path, **arrays)
    with pytest.raises(ValueError, match=reason):
        RecordCache.load(path)


def test_nan_reflectance_is_reported_and_kept_out_of_the_image():
    d = mi.cornell_box()
    d['sensor']['film'].update(width=24, height=24)
    d['white']['reflectance'] = {'type': 'rgb', 'value': [float('nan'), 0.5, 0.5]}
    scene = mi.load_dict(d)
    integ = splat_integrator(hemisphere_samples=32)
    img = np.array(mi.render(scene, integrator=integ, spp=2))
    assert integ.stats['invalid_samples'] > 0
    assert np.all(np.isfinite(img))


def test_unsupported_sensor_says_why():
    d = mi.cornell_box()
    d['sensor'] = {'type': 'radiancemeter', 'origin': [0, 0, 3.9], 'direction': [0, 0, -1],
                   'film': {'type': 'hdrfilm', 'width': 1, 'height': 1}}
    assert_render_fails(mi.load_dict(d), 'RadianceMeter cannot be splatted')


def test_batch_sensor_renders_each_view_like_path():
    """A batch of two perspective views: each view's part of the film
    matches `path`, with the placement of a single view (no runaway).  (It
    runs in the suite's process: Dr.Jit 1.5 once aborted this render after
    some fifty others with "invalid redefinition of function", a function
    traced as a direct and as an indirect callable in one kernel when the
    number of registered plugins changed mid-render; renders now pause
    Python's garbage collector and keep pointer arrays two wide, see
    docs/engineering-notes.md.)"""
    d = mi.cornell_box()
    T = mi.ScalarTransform4f
    a = {k: v for k, v in d['sensor'].items() if k not in ('film', 'sampler')}
    b = dict(a, to_world=T().look_at(origin=[0.5, 0, 3.9], target=[0, 0, 0], up=[0, 1, 0]))
    d['sensor'] = {'type': 'batch', 'a': a, 'b': b, 'sampler': {'type': 'independent'},
                   'film': {'type': 'hdrfilm', 'width': 128, 'height': 64,
                            'rfilter': {'type': 'box'}}}
    scene = mi.load_dict(d)
    integ = splat_integrator()
    img = np.array(mi.render(scene, integrator=integ, spp=4, seed=1))
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                             spp=512, seed=2))
    assert img.shape == (64, 128, 3) and integ.stats['views'] == 2
    assert integ.stats['uncovered'] == 0 and integ.stats['records'] < 2000
    for v in (slice(0, 64), slice(64, 128)):
        assert abs(img[:, v].mean() / ref[:, v].mean() - 1) < 0.02
    assert not np.allclose(img[:, :64], img[:, 64:], rtol=0.05)

def test_orthographic_sensor_matches_path():
    d = mi.cornell_box()
    T = mi.ScalarTransform4f
    d['sensor'] = {'type': 'orthographic',
                   'to_world': T().look_at(origin=[0, 0, 3.9], target=[0, 0, 0], up=[0, 1, 0])
                   @ T().scale([1.1, 1.1, 1]),
                   'film': {'type': 'hdrfilm', 'width': 40, 'height': 32,
                            'rfilter': {'type': 'box'}}}
    scene = mi.load_dict(d)
    img = np.array(mi.render(scene, integrator=splat_integrator(), spp=16, seed=1))
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                             spp=1024, seed=2))
    assert img.mean() == pytest.approx(ref.mean(), rel=0.02)
    blur = lambda a: a.reshape(4, 8, 5, 8, 3).mean((1, 3))  # noqa: E731
    assert np.abs(blur(img) - blur(ref)).max() < 0.06 * blur(ref).max()


def test_render_that_cannot_fit_fails_before_it_starts():
    """A film too large for the machine's memory is refused at once, with
    the memory it would need (LLVM backend)."""
    if not mi.variant().startswith('llvm'):
        pytest.skip('the memory check reads the host memory (LLVM backend)')
    scene = mi.load_dict({'type': 'scene', 'sky': {'type': 'constant'},
                          'sensor': {'type': 'perspective', 'film': {
                              'type': 'hdrfilm', 'width': 200_000, 'height': 200_000}}})
    assert_render_fails(scene, 'GiB, more than this machine has')


def assert_render_fails(scene, message):
    """mi.render raises, and some error of the chain (Mitsuba wraps the
    plugin's) says ``message``."""
    with pytest.raises(Exception) as e:
        mi.render(scene, integrator=splat_integrator(), spp=1)
    chain, err = [], e.value
    while err is not None:
        chain.append(str(err))
        err = err.__cause__
    assert any(message in m for m in chain), chain


def test_truncated_cache_file_is_a_value_error_naming_it(tmp_path):
    """A cache file cut short (a copy interrupted) is a ValueError that names
    the file, not the zip module's own exception."""
    from mi_splat import RecordCache
    scene = cornell(16)
    integ = splat_integrator(hemisphere_samples=32)
    mi.render(scene, integrator=integ, spp=1)
    path = tmp_path / 'records.npz'
    integ.cache.save(path)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    with pytest.raises(ValueError, match='records.npz.*not a record cache'):
        RecordCache.load(path)


def test_an_interrupted_render_says_so_and_leaves_the_integrator_usable(monkeypatch):
    """Ctrl-C during a render: integrator.render raises KeyboardInterrupt
    naming the plugin, and the next render of the same integrator is the
    render it would have been (the records made before the interrupt stay)."""
    from mi_splat import pipeline
    scene = cornell(16)
    integ = splat_integrator(hemisphere_samples=32)
    reference = np.array(mi.render(scene, integrator=splat_integrator(hemisphere_samples=32),
                                   spp=1, seed=4))
    original = pipeline._direct

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(pipeline, '_direct', interrupted)
    with pytest.raises(KeyboardInterrupt, match='radiance_cache_splat: render interrupted'):
        integ.render(scene, seed=4, spp=1)
    monkeypatch.setattr(pipeline, '_direct', original)
    assert integ.context.scene is None         # (the scene is not kept: no cycle)
    made = len(integ.cache)
    assert made > 0
    integ.clear_cache()
    again = np.array(mi.render(scene, integrator=integ, spp=1, seed=4))
    np.testing.assert_allclose(again, reference, rtol=1e-5, atol=1e-6)


def test_a_refused_parameter_is_the_first_line_a_user_reads(capfd):
    """Mitsuba reports a plugin's error after its own context and a
    traceback; the plugin logs it first."""
    with pytest.raises(Exception):
        splat_integrator(accuracy=-1.0)
    err = capfd.readouterr()
    first = next(line for line in (err.err + err.out).splitlines() if line.strip())
    assert "radiance_cache_splat: 'accuracy' must be" in first
