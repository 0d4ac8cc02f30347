"""The compile tax: what a new resolution, parameter or light costs a user.

    python benchmarks/compile_tax.py [--scene cornell_box] [--spp 4] [--json out.json]

From an empty Dr.Jit kernel cache (a fresh ``HOME`` for every child
process, as on a fresh machine):

1. the first render at 128^2 in a new process, for ``radiance_cache_splat``
   and for ``path`` (``max_depth=3``), then both again in new processes with
   the kernels on disk;
2. in one process, after a render at 128^2, each change a Jupyter user
   makes: 160^2, 200^2, 256^2, ``accuracy`` 0.3, spp 8, seed 1, the light's
   colour through ``mi.traverse``, the scene loaded again with another light
   colour (every scene kept alive: the first change is the first render
   while two scenes are); and, in a process of its own, 160^2 loaded into
   the same variable as the 128^2 scene, which frees it, as a notebook
   does, then 200^2, 256^2 and 128^2 again through the film's ``size`` in
   ``mi.traverse`` (Mitsuba's way to resize without loading again).  For each: its time, the kernels it compiled (Dr.Jit's kernel
   history: JIT launches that were not in the cache), and its warm time (the
   same render again);
3. the kernel launches of a warm render at 256^2.

The issue's bars: every change compiles at most 2 kernels and takes at most
1.5x its warm time; the first render is at most 5x ``path``'s with an empty
cache and 3x with the kernels on disk; at most 150 launches per warm render.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _child(args):
    """Runs in a fresh process (HOME set by the parent)."""
    import drjit as dr
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401

    scene_file = str(ROOT / 'scenes' / f'{args.scene}.xml')
    out = {}

    def compiled(integrator):
        """The render's kernels: the integrator's own log (stats['jit'],
        which reads Dr.Jit's history during the render) and what the
        history holds besides (path's kernels, anything after the render)."""
        hist = dr.kernel_history()
        jit = [h for h in hist if h['type'] == dr.KernelType.JIT]
        out = {'launches': len(hist),
               'compiled': sum(1 for h in jit if not h.get('cache_hit')),
               'from_disk': sum(1 for h in jit if h.get('cache_hit') and h.get('cache_disk')),
               'codegen_s': sum(h.get('codegen_time', 0.0) for h in jit) / 1e3,
               'backend_s': sum(h.get('backend_time', 0.0) for h in jit) / 1e3}
        own = getattr(integrator, 'stats', {}).get('jit')
        if own:
            out['launches'] += own['launches']
            out['compiled'] += own['compiled']
            out['from_disk'] += own['disk']
            out['codegen_s'] += own['codegen_s']
            out['backend_s'] += own['backend_s']
            out['host_reads'] = own['host_reads']
        return out

    def timed(fn, integrator):
        dr.sync_thread()
        dr.kernel_history_clear()
        if hasattr(integrator, 'stats'):
            integrator.stats = {}
        t = time.perf_counter()
        img = fn()
        dr.eval(img)
        dr.sync_thread()
        s = time.perf_counter() - t
        return s, compiled(integrator)

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    if args.mode == 'rebind':
        # as a Jupyter user changes the resolution: ``scene = mi.load_file(...)``
        # again, so the 128^2 scene is freed once the 160^2 one is loaded
        scene = mi.load_file(scene_file, res=128, spp=args.spp)
        integ = scene.integrator()
        mi.render(scene, integrator=integ, spp=args.spp)
        dr.sync_thread()
        scene = mi.load_file(scene_file, res=160, spp=args.spp)
        integ = scene.integrator()
        s, c = timed(lambda: mi.render(scene, integrator=integ, spp=args.spp), integ)
        integ.clear_cache()
        w, _ = timed(lambda: mi.render(scene, integrator=integ, spp=args.spp), integ)
        steps = [{'name': '160^2, scene variable rebound', 'seconds': s, 'warm': w, **c}]
        # the film's size through ``mi.traverse`` (no scene loaded again)
        params = mi.traverse(scene)
        key = next(k for k in params.keys() if k.endswith('film.size'))
        for res in (200, 256, 128):
            params[key] = mi.ScalarVector2u(res, res)
            params.update()
            integ.clear_cache()
            s, c = timed(lambda: mi.render(scene, integrator=integ, spp=args.spp), integ)
            integ.clear_cache()
            w, _ = timed(lambda: mi.render(scene, integrator=integ, spp=args.spp), integ)
            steps.append({'name': f'{res}^2, film size through mi.traverse',
                          'seconds': s, 'warm': w, **c})
        out = {'steps': steps}
    elif args.mode in ('first', 'path'):
        scene = mi.load_file(scene_file, res=128, spp=args.spp)
        integrator = mi.load_dict({'type': 'path', 'max_depth': 3}) if args.mode == 'path' \
            else scene.integrator()
        s, c = timed(lambda: mi.render(scene, integrator=integrator, spp=args.spp), integrator)
        out = {'seconds': s, **c}
    else:
        def load(res=128, colour=None):
            sc = mi.load_file(scene_file, res=res, spp=args.spp)
            if colour is not None:
                _set_light(sc, colour)
            return sc

        steps = []
        base = load()
        integ = base.integrator()
        s, c = timed(lambda: mi.render(base, integrator=integ, spp=args.spp), integ)
        steps.append(('first 128^2', s, c, None))
        integ.clear_cache()
        s, c = timed(lambda: mi.render(base, integrator=integ, spp=args.spp), integ)
        steps.append(('128^2 again', s, c, None))

        def change(name, make):
            scene, integrator, spp, seed = make()
            render = lambda: mi.render(scene, integrator=integrator, spp=spp, seed=seed)  # noqa
            s, c = timed(render, integrator)
            integrator.clear_cache()                # the same work again, kernels warm
            w, _ = timed(render, integrator)
            steps.append((name, s, c, w))

        for res in (160, 200, 256):
            change(f'{res}^2', lambda res=res: _fresh(load(res), None, args.spp, 0))
        change('accuracy 0.3', lambda: _fresh(base, {'accuracy': 0.3}, args.spp, 0))
        change('spp 8', lambda: _fresh(base, None, 8, 0))
        change('seed 1', lambda: _fresh(base, None, args.spp, 1))

        def traverse():
            sc = load()
            integ = sc.integrator()
            mi.render(sc, integrator=integ, spp=args.spp)
            dr.sync_thread()
            _set_light(sc, (12.0, 12.0, 12.0), traverse=True)
            integ.clear_cache()
            return sc, integ, args.spp, 0
        change('light colour (mi.traverse)', traverse)
        change('scene loaded again, other light colour',
               lambda: _fresh(load(colour=(10.0, 14.0, 8.0)), None, args.spp, 0))

        # launches of a warm render at 256^2
        sc256 = load(256)
        integ256 = sc256.integrator()
        mi.render(sc256, integrator=integ256, spp=args.spp)
        integ256.clear_cache()
        s, c = timed(lambda: mi.render(sc256, integrator=integ256, spp=args.spp), integ256)
        steps.append(('warm 256^2 (launches)', s, c, None))
        out = {'steps': [{'name': n, 'seconds': s, 'warm': w, **c} for n, s, c, w in steps]}
    print('RESULT ' + json.dumps(out))


def _set_light(scene, colour, traverse=False):
    import mitsuba as mi
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith('emitter.radiance.value'))
    params[key] = mi.Color3f(*colour)
    params.update()


def _fresh(scene, overrides, spp, seed):
    import mitsuba as mi
    params = scene.integrator().parameters() if hasattr(scene.integrator(), 'parameters') \
        else {}
    params.update(overrides or {})
    integrator = mi.load_dict({'type': 'radiance_cache_splat', **params})
    return scene, integrator, spp, seed


def _run(mode, home, args):
    env = {**os.environ, 'HOME': home}
    cmd = [sys.executable, __file__, '--child', mode, '--scene', args.scene,
           '--spp', str(args.spp)]
    t = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    line = [ln for ln in out.stdout.splitlines() if ln.startswith('RESULT ')]
    if out.returncode != 0 or not line:
        sys.stderr.write(out.stdout + out.stderr)
        raise SystemExit(f'child {mode} failed ({out.returncode})')
    res = json.loads(line[0][len('RESULT '):])
    res['process_seconds'] = wall
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scene', default='cornell_box')
    p.add_argument('--spp', type=int, default=4)
    p.add_argument('--json', help='also write the results as JSON')
    p.add_argument('--child', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        args.mode = args.child
        return _child(args)

    results = {}
    with tempfile.TemporaryDirectory() as empty, tempfile.TemporaryDirectory() as seq_home:
        # first renders: empty kernel cache, then with the kernels on disk
        results['splat_cold'] = _run('first', empty, args)
        with tempfile.TemporaryDirectory() as empty2:
            results['path_cold'] = _run('path', empty2, args)
            results['path_disk'] = _run('path', empty2, args)
        results['splat_disk'] = _run('first', empty, args)
        results['sequence'] = _run('sequence', seq_home, args)
    with tempfile.TemporaryDirectory() as rebind_home:
        results['rebind'] = _run('rebind', rebind_home, args)

    sc, pc = results['splat_cold'], results['path_cold']
    sd, pd = results['splat_disk'], results['path_disk']
    print(f'first render at 128^2, new process ({args.scene}, {args.spp} spp):')
    print(f'  empty kernel cache: splat {sc["seconds"]:.2f} s ({sc["compiled"]} kernels '
          f'compiled), path {pc["seconds"]:.2f} s ({pc["compiled"]}): '
          f'{sc["seconds"] / pc["seconds"]:.1f}x (bar 5x)')
    print(f'  kernels on disk:    splat {sd["seconds"]:.2f} s, path {pd["seconds"]:.2f} s: '
          f'{sd["seconds"] / pd["seconds"]:.1f}x (bar 3x)')
    print('\nin one process, after a render at 128^2:')
    print(f'  {"change":40s} {"time":>7s} {"warm":>7s} {"ratio":>6s} {"compiled":>8s} '
          f'{"launches":>8s} {"codegen+backend":>15s}')
    for st in results['sequence']['steps'] + results['rebind']['steps']:
        warm = st['warm']
        ratio = f'{st["seconds"] / warm:.2f}' if warm else ''
        print(f'  {st["name"]:40s} {st["seconds"]:7.2f} {warm or 0:7.2f} {ratio:>6s} '
              f'{st["compiled"]:8d} {st["launches"]:8d} '
              f'{st["codegen_s"] + st["backend_s"]:15.2f}')
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
