"""How a reference's samples are cut into passes and chunks: by the spp, the
seed and the image size alone, so that any cluster (or none) renders the
same passes and adds them in the same order."""

from mi_splat import reference as refmod


def test_passes_are_sized_by_the_image():
    assert refmod.pass_spp(128 * 128) == 256             # (the most, for small images)
    assert refmod.pass_spp(1000 * 1000) == 4             # (4M samples a pass at most)
    assert refmod.pass_spp(4000 * 4000) == 1
    for pixels in (16, 128 * 128, 1000 * 1000, 3000 * 2000):
        k = refmod.pass_spp(pixels)
        assert k & (k - 1) == 0 and (k == 1 or k * pixels <= refmod.PASS_SAMPLES)


def test_chunks_cover_the_spp_in_order_with_fixed_seeds():
    plan = refmod.chunks(8192, 1, 1000 * 1000)
    flat = [p for chunk in plan for p in chunk]
    assert sum(n for n, _ in flat) == 8192
    assert flat == refmod.passes(8192, 1, 4)             # (the passes, in their order)
    assert {sum(n for n, _ in c) for c in plan} == {16}  # (16M samples a chunk)
    assert refmod.chunks(8192, 2, 1000 * 1000) != plan   # (another seed, other passes)
    assert refmod.chunks(100, 1, 64) == [refmod.passes(100, 1, 256)]


def test_one_core_keeps_two_threads_for_mitsubas_exr_io(tmp_path):
    """On one core (``taskset``), Dr.Jit's default of one thread would hang
    Mitsuba 3.9 in any EXR read or write: the project's own processes
    (``threads.configure``: the command line, cluster workers) keep 2
    threads outside its renders, which run on one; importing the plugin
    changes nothing."""
    import shutil
    import subprocess
    import sys
    if not shutil.which('taskset'):
        import pytest
        pytest.skip('no taskset')
    code = f'''
import drjit as dr, mitsuba as mi, numpy as np
mi.set_variant({mi_variant()!r})
import mi_splat
from mi_splat import threads
assert dr.thread_count() == 1 and threads._RENDER['threads'] is None
threads.configure()
assert dr.thread_count() == 2 and threads._RENDER['threads'] == 1
mi.Bitmap(np.ones((300, 300, 3), np.float32)).write({str(tmp_path / 'x.exr')!r})
seen = []
with threads.rendering():
    seen.append(dr.thread_count())
assert seen == [1] and dr.thread_count() == 2
print('ok')
'''
    out = subprocess.run(['taskset', '-c', '0', sys.executable, '-c', code], timeout=60,
                         capture_output=True, text=True)
    assert out.stdout.strip() == 'ok', out.stderr


def mi_variant():
    from conftest import VARIANT
    return VARIANT


def tiny(res: int = 8, light: float = 1.0) -> dict:
    """A scene dict for the tests below ('test_reference:tiny')."""
    return {'type': 'scene', 'sensor': {'type': 'perspective', 'film': {
        'type': 'hdrfilm', 'width': res, 'height': res, 'rfilter': {'type': 'box'}}},
        'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': light}}}


def test_scenes_named_by_function():
    import pytest

    from mi_splat import named
    assert named.is_function('test_reference:tiny')
    assert not named.is_function('scenes/cornell_box.xml')
    scene = named.load('test_reference:tiny', 12, light=2.0)        # (it takes res)
    assert tuple(scene.sensors()[0].film().size()) == (12, 12)
    box = named.load('mitsuba:cornell_box', 20)                      # (it does not)
    assert tuple(box.sensors()[0].film().size()) == (20, 20)
    assert named.stem('mitsuba:cornell_box') == 'cornell_box'
    assert named.function_key('test_reference:tiny') != named.function_key('mitsuba:cornell_box')
    with pytest.raises(ValueError, match='cannot import it'):
        named.load('test_reference:no_such', 8)
    with pytest.raises(TypeError, match='not a scene dict'):
        named.load('test_reference:mi_variant', 8)
