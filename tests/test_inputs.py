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
    ('min_radius', -1.0), ('max_radius', 1.0), ('emitter_samples', -1),
    ('bsdf_samples', -3), ('max_records', 0), ('max_passes', 0),
    ('placement', 'random'), ('gradients', 'yes'), ('direct_light', 'shadowmap'),
    ('direct_supersampling', 0), ('direct_supersampling', 65), ('direct_supersampling', 1.5),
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
    with pytest.raises(Exception, match='unreferenced'):
        splat_integrator(acuracy=0.1)


def test_integer_for_float_parameter_is_accepted():
    assert splat_integrator(min_radius=3, max_radius=30).max_radius == 30.0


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
        assert img.min() >= 0, name
    for name, arr in integ.cache.to_numpy().items():
        assert np.all(np.isfinite(arr)), name
