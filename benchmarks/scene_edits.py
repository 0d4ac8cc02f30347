"""What following the scene costs a render (mi_splat.scene_state).

    python benchmarks/scene_edits.py [--shapes 3000] [--materials 1000] [--triangles 1700000]

Per scene: the traversal made once per scene (``SceneState``), the reading
of every parameter's identity made at each render (``edits()``), and the
tables an edit makes anew (light routing; glossy materials where a BSDF was
edited), medians of 20 runs each.  Scenes: the Cornell box, the glossy
Cornell box, Sponza, and a synthetic one with ``--shapes`` shapes sharing
``--materials`` materials and one mesh of ``--triangles`` triangles (the
identities are read without touching the data: a mesh costs what its
parameters do, whatever its size).
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import time

import drjit as dr
import mitsuba as mi
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def median_seconds(fn, runs: int = 20) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synthetic(shapes: int, materials: int, triangles: int) -> mi.Scene:
    T = mi.ScalarTransform4f
    d = {'type': 'scene'}
    for i in range(shapes):
        d[f's{i}'] = {'type': 'rectangle', 'to_world': T().translate([2.0 * i, 0, 0]),
                      'bsdf': {'type': 'diffuse', 'reflectance': {
                          'type': 'rgb', 'value': [0.5, 0.5, (i % materials + 1) / materials]}}}
    n = int(np.sqrt(triangles / 2)) + 1
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], -1).astype(np.float32)
    q = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None]).ravel()
    f = np.concatenate([np.stack([q, q + 1, q + n], -1), np.stack([q + 1, q + n + 1, q + n], -1)])
    mesh = mi.Mesh('big', n * n, len(f))
    params = mi.traverse(mesh)
    params['vertex_positions'] = dr.ravel(mi.Point3f(v.T))
    params['faces'] = dr.ravel(mi.Vector3u(f.astype(np.uint32).T))
    params.update()
    d['mesh'] = mesh
    d['sensor'] = {'type': 'perspective'}
    return mi.load_dict(d)


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--shapes', type=int, default=3000)
    p.add_argument('--materials', type=int, default=1000)
    p.add_argument('--triangles', type=int, default=1_700_000)
    args = p.parse_args()
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat.scene_state import SceneState
    integ = mi.load_dict({'type': 'radiance_cache_splat'})
    scenes = {name: lambda name=name: mi.load_file(str(ROOT / 'scenes' / f'{name}.xml'))
              for name in ('cornell_box', 'cornell_glossy', 'sponza')}
    scenes['synthetic'] = lambda: synthetic(args.shapes, args.materials, args.triangles)
    print('| scene | parameters | traversal (once per scene) | identities (each render) '
          '| routing anew | materials anew |')
    print('|---|---|---|---|---|---|')
    for name, make in scenes.items():
        scene = make()
        state = SceneState(scene)
        once = median_seconds(lambda: SceneState(scene), 5)
        each = median_seconds(state.edits)
        with integ.bound(scene) as ctx:
            routing = median_seconds(lambda: integ._context(scene, list(scene.shapes()),
                                                            ctx.materials), 5)
            whole = median_seconds(lambda: integ._context(scene, list(scene.shapes())), 5)
        print(f'| {name} | {len(state._entries):,} | {once * 1e3:.2f} ms | {each * 1e3:.2f} ms '
              f'| {routing * 1e3:.1f} ms | {(whole - routing) * 1e3:.1f} ms |')


if __name__ == '__main__':
    main()
