"""Kernel hygiene (mi_splat.jit, mi_splat.camera): values that enter
kernels as inputs, exact division by them, camera rays equal to Mitsuba's,
and renders that differ in a value compile no kernel."""

import gc

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, splat_integrator
from mi_splat import jit
from mi_splat.camera import Camera

T = mi.ScalarTransform4f


def test_divisor_equals_numpy_division():
    """jit.Divisor (multiply-high, shift, one correction) gives n // d and
    n % d for every 32-bit n, here random ones and the edges."""
    rng = np.random.default_rng(3)
    n = np.concatenate([rng.integers(0, 1 << 32, 20000, dtype=np.uint64),
                        [0, 1, 2, (1 << 31) - 1, 1 << 31, (1 << 32) - 2, (1 << 32) - 1]])
    n = n.astype(np.uint32)
    for d in (1, 2, 3, 5, 7, 10, 64, 255, 640, 1000, 65537, 1000003, (1 << 31) - 1, 1 << 31,
              (1 << 32) - 1):
        q, r = jit.Divisor(d).divmod(mi.UInt32(n))
        np.testing.assert_array_equal(np.array(q), n // np.uint32(d), err_msg=f'd={d}')
        np.testing.assert_array_equal(np.array(r), n % np.uint32(d), err_msg=f'd={d}')
    with pytest.raises(ValueError, match='positive'):
        jit.Divisor(0)


def test_values_are_inputs_not_literals():
    """A kernel that reads jit.values is the same kernel whatever the values."""
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        hashes = set()
        for k in (3, 4, 5, 1000):
            dr.kernel_history_clear()
            v = jit.values(mi.UInt32, a=k, b=2 * k)
            x = dr.arange(mi.UInt32, 100) * v.a + v.b
            dr.eval(x)
            assert np.array(x)[7] == 7 * k + 2 * k
            hashes |= {h['hash'] for h in dr.kernel_history() if h['type'] == dr.KernelType.JIT}
        assert len(hashes) == 1
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def sensors():
    film = {'type': 'hdrfilm', 'width': 40, 'height': 30, 'crop_offset_x': 5,
            'crop_offset_y': 3, 'crop_width': 24, 'crop_height': 20}
    to_world = T().look_at(origin=[0.3, 0.2, 4], target=[0, 0, 0], up=[0, 1, 0])
    return {
        'perspective': {'type': 'perspective', 'fov': 38, 'to_world': to_world, 'film': film,
                        'principal_point_offset_x': 0.1, 'principal_point_offset_y': -0.05,
                        'near_clip': 0.05, 'far_clip': 500},
        'thinlens': {'type': 'thinlens', 'fov': 45, 'to_world': to_world, 'film': film,
                     'aperture_radius': 0.1, 'focus_distance': 3.0},
        'orthographic': {'type': 'orthographic', 'to_world': to_world @ T().scale([2, 2, 1]),
                         'film': film}}


@pytest.mark.parametrize('kind', ['perspective', 'thinlens', 'orthographic'])
def test_camera_rays_equal_the_sensors(kind):
    """Camera.rays replays the sensor's sample_ray_differential with the
    film's numbers as kernel inputs: the same rays, bit for bit."""
    sensor = mi.load_dict(sensors()[kind])
    rng = np.random.default_rng(5)
    u = mi.Point2f(*rng.random((2, 500)).astype(np.float32))
    a = mi.Point2f(*rng.random((2, 500)).astype(np.float32))
    ours, w = Camera.of(sensor).rays(u, a)
    theirs, w_ref = sensor.sample_ray_differential(time=sensor.shutter_open(), sample1=0.0,
                                                   sample2=u, sample3=a)
    for name in ('o', 'd', 'o_x', 'o_y', 'd_x', 'd_y'):
        np.testing.assert_array_equal(np.array(getattr(ours, name)),
                                      np.array(getattr(theirs, name)), err_msg=name)
    np.testing.assert_array_equal(np.array(ours.maxt), np.array(theirs.maxt))
    np.testing.assert_array_equal(np.array(w), np.array(w_ref))


def test_a_render_that_differs_in_a_value_compiles_nothing():
    """After one render, another seed, another accuracy (a new integrator),
    another spp and another light colour (mi.traverse) reuse every kernel:
    stats['jit'] counts none compiled."""
    gc.collect()                # (a scene freed during the test would change the
    scene = cornell(24)         # registered plugins, which kernels dispatch over)
    base = splat_integrator(hemisphere_samples=64)
    mi.render(scene, integrator=base, spp=2, seed=0)
    compiled = {}
    for name, params, spp in (('seed', {}, 2), ('accuracy', {'accuracy': 0.3}, 2),
                              ('spp', {}, 3)):
        integ = splat_integrator(hemisphere_samples=64, **params)
        mi.render(scene, integrator=integ, spp=spp, seed=2)
        compiled[name] = integ.stats['jit']['compiled']
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith('emitter.radiance.value'))
    params[key] = mi.Color3f(30.0, 20.0, 10.0)
    params.update()
    base.clear_cache()
    mi.render(scene, integrator=base, spp=2, seed=3)
    compiled['light'] = base.stats['jit']['compiled']
    assert compiled == dict.fromkeys(compiled, 0)


def test_traced_lobes_compile_nothing_at_another_seed():
    """A glass sphere (traced lobes, gathers of the records where they
    lead): after two renders, renders at other seeds compile no kernel (the
    records' grid cell size is an input)."""
    from test_materials import cornell_sphere_scene
    gc.collect()
    # (the glass sphere and depth of test_materials' glass test: its kernels,
    # compiled there or here, serve both)
    scene = cornell_sphere_scene({'type': 'dielectric'}, radius=0.3)
    integ = splat_integrator(max_depth=8)
    compiled = []
    for seed in range(4):
        integ.clear_cache()
        mi.render(scene, integrator=integ, spp=4, seed=seed)
        compiled.append(integ.stats['jit']['compiled'])
    assert compiled[2:] == [0, 0], compiled
