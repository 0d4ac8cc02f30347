"""The reference job on a Dask cluster: measured on this machine, projected beyond it.

    python benchmarks/cluster.py [--spp 4096] [--repeats 2] [--json benchmarks/results/cluster.json]

1. Throughput: ``python -m mi_splat reference scenes/sponza.xml --res 128
   --spp N`` from an empty reference cache (the kernels on disk), timed
   whole by this process, in this process's way (no cluster) and on local
   clusters: one worker pinned to one core (the job under ``taskset -c 0``),
   two one-core workers (``local:2``), one worker with both cores
   (``local:1``).  Samples per second per core from the wall time, cluster
   start and scene loads included.
2. The measured inputs of the model, in one ``local:2`` job under Dask's
   ``performance_report`` (``benchmarks/results/cluster_report.html``):
   each chunk's compute time from the task stream and the bytes its result
   moves (its serialized size; the scheduler's own count beside it); the
   scheduler's cost per task (2,000 tasks that do nothing); on one worker,
   a pass's fixed cost (passes of 1 to 16 spp fitted by a line), the cost
   per sample (a 64-spp pass), and a worker's start (scene load, first
   render's kernels).
3. The model: a 1000^2 Sponza reference of 16,384 spp on W = 8, 64, 512
   one-core workers, for chunks (tasks) of 4 to 2,048 spp: its wall time,
   and its overhead over the ideal ``samples x cost per sample / W``
   (worker start, fixed cost per pass, a chunk's float64 sum over a 10
   Gbit/s link, idle workers when there are fewer chunks than workers, the
   scheduler and the client's link as serial limits); the chunk sizes under
   5%, and the project's rule (:func:`mi_splat.reference.chunks`).  The
   chart goes to ``docs/charts/cluster_scaling.png``.

``--part sweep``: the sweep of the Cornell box at 128^2 in this process, on
``local:1``, in a process on one core, and on ``local:2``, in turn,
``--repeats`` times each (its relMSE column and speedups).  ``--part animation``: Sponza's walkthrough at 128^2,
sequential (100 new records a frame) against a frozen cache built over its
key frames, its frames rendered here and on ``local:2``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENE = ROOT / 'scenes' / 'sponza.xml'
RES = 128
LINK = 1.25e9           # bytes per second: a 10 Gbit/s link (an assumption, not measured)


def _reference_job(spp: int, cluster: str | None, one_core: bool) -> float:
    """Wall seconds of the CLI's reference job from an empty reference cache."""
    with tempfile.TemporaryDirectory() as cache:
        cmd = [sys.executable, '-m', 'mi_splat', 'reference', str(SCENE), '--res', str(RES),
               '--spp', str(spp)] + (['--cluster', cluster] if cluster else [])
        if one_core:
            cmd = ['taskset', '-c', '0'] + cmd
        env = {**os.environ, 'MI_SPLAT_CACHE': cache}
        t = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=ROOT)
        return time.perf_counter() - t


CONFIGS = (  # (name, cluster, cores, under taskset -c 0)
    ('one-core worker', 'local:1', 1, True),
    ('two one-core workers', 'local:2', 2, False),
    ('this process, 2 threads', None, 2, False),
    ('one worker, both cores', 'local:1', 2, False),
)


def throughput(spp: int, repeats: int) -> list:
    rows = []
    for name, cl, cores, one in CONFIGS:
        walls = [_reference_job(spp, cl, one) for _ in range(repeats if one or cl == 'local:2'
                                                             else 1)]
        wall = statistics.median(walls)
        rows.append({'config': name, 'cluster': cl, 'cores': cores, 'walls': walls,
                     'wall': wall, 'samples_per_s_per_core': RES * RES * spp / wall / cores})
        print(f'{name:28s} {wall:7.1f} s  {rows[-1]["samples_per_s_per_core"] / 1e6:.2f} M '
              f'samples/s/core  (runs {", ".join(f"{w:.1f}" for w in walls)})', flush=True)
    return rows


def _noop(i):
    return i


def _pass_costs(variant: str) -> dict:
    """On a worker: scene load, first render, and warm passes of 16-256 spp."""
    import drjit as dr
    import mitsuba as mi

    from mi_splat import cluster, reference
    cluster.setup_worker(variant)
    t = time.perf_counter()
    scene = reference.load_scene(str(SCENE), RES)
    load = time.perf_counter() - t
    integrator = mi.load_dict({'type': 'path', 'max_depth': 3})

    def timed(spp, seed):
        t = time.perf_counter()
        img = mi.render(scene, integrator=integrator, spp=spp, seed=seed)
        dr.eval(img)
        dr.sync_thread()
        return time.perf_counter() - t
    first = timed(16, 0)
    warm = {spp: min(timed(spp, s) for s in range(1, 6)) for spp in (1, 2, 4, 8, 16, 64)}
    return {'load': load, 'first': first, 'warm': warm, 'threads': cluster.threads()}


def inputs(perf_report: pathlib.Path) -> dict:
    """The model's measured inputs, from one local:2 job."""
    import mitsuba as mi
    from distributed import performance_report

    from mi_splat import cluster, reference
    out = {}
    with cluster.client('local:2') as c, tempfile.TemporaryDirectory() as cache:
        with performance_report(filename=str(perf_report)):
            t = time.perf_counter()
            reference.reference(SCENE, RES, spp=2048, cache_dir=cache, show_progress=False,
                                cluster=c.scheduler.address)
            out['job_wall'] = time.perf_counter() - t
        stream = c.get_task_stream()
        tasks = [s for s in stream if '_render_chunk' in str(s['key'])]
        comp = [sum(x['stop'] - x['start'] for x in s['startstops'] if x['action'] == 'compute')
                for s in tasks]
        out['chunk_compute'] = {'n': len(comp), 'median': statistics.median(comp),
                                'max': max(comp), 'min': min(comp),
                                'spp': reference.chunks(1024, 1, RES * RES)[0][0][0] * len(
                                    reference.chunks(1024, 1, RES * RES)[0])}
        # the bytes a chunk's result moves, as the scheduler counts them
        scene = reference.load_scene(str(SCENE), RES)
        one = reference.chunks(1024, 1, reference.film_pixels(scene))[0][:1]
        del scene
        held = [c.submit(reference._render_chunk, str(SCENE), RES, 3, one, mi.variant(),
                         pure=False) for _ in range(2)]
        from distributed.protocol import serialize_bytes
        results = c.gather(held)
        out['chunk_bytes'] = statistics.median(len(serialize_bytes(r)) for r in results)
        out['chunk_bytes_scheduler'] = statistics.median(     # (its memory accounting)
            c.nbytes([f.key for f in held]).values())
        del held, results
        # the scheduler's cost per task: many tasks that do nothing
        t = time.perf_counter()
        futures = c.map(_noop, range(2000), pure=False)
        c.gather(futures)
        out['scheduler_per_task'] = (time.perf_counter() - t) / 2000
        worker = sorted(c.scheduler_info()['workers'])[0]
        out['worker'] = c.submit(_pass_costs, mi.variant(), workers=[worker],
                                 pure=False).result()
    w = out['worker']['warm']
    spps = [k for k in sorted(w) if k <= 16]      # (the fixed cost: small passes)
    xs, ys = [float(s) for s in spps], [w[s] for s in spps]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    out['fixed_per_pass'] = max(0.0, my - slope * mx)
    out['per_sample'] = (w[64] - out['fixed_per_pass']) / (64 * RES * RES)   # (one core)
    out['worker_start'] = out['worker']['load'] + max(0.0, out['worker']['first'] - w[16])
    return out


def model(m: dict, res: int = 1000, spp: int = 16384, workers=(8, 64, 512),
          chunk_sizes=(4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048)) -> dict:
    """Projected wall and overhead of a ``res``^2 reference of ``spp`` (two
    halves) on W one-core workers, per chunk size (spp of one task; its
    passes of :func:`mi_splat.reference.pass_spp` spp each)."""
    from mi_splat import reference
    px = res * res
    per_sample = m['per_sample']                 # (one core)
    fixed = m['fixed_per_pass']                  # (launches and Python: not per pixel)
    passes = reference.pass_spp(px)
    chunk_bytes = m['chunk_bytes'] * px / (RES * RES)     # (measured, per pixel)
    ideal = {W: spp * px * per_sample / W for W in workers}
    out = {'pass_spp': passes, 'rule_chunk_spp': reference.CHUNK_SAMPLES // px}
    for W in workers:
        rows = []
        for k in chunk_sizes:
            P = 2 * math.ceil(spp / 2 / k)
            task = max(1, k // passes) * fixed + k * px * per_sample + chunk_bytes / LINK
            wall = m['worker_start'] + math.ceil(P / W) * task
            serial = {'scheduler': P * m['scheduler_per_task'], 'link': P * chunk_bytes / LINK}
            rows.append({'chunk_spp': k, 'chunks': P, 'wall': max(wall, *serial.values()),
                         'overhead': max(wall, *serial.values()) / ideal[W] - 1,
                         'client_bytes': P * chunk_bytes, **serial})
        under = [r for r in rows if r['overhead'] < 0.05]
        out[W] = {'ideal': ideal[W], 'rows': rows,
                  'under_5pct': [r['chunk_spp'] for r in under],
                  'rule': next(r for r in rows if r['chunk_spp'] == out['rule_chunk_spp'])}
    return out


def chart(proj: dict, path: pathlib.Path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4))
    for W, p in proj.items():
        if not isinstance(W, int):
            continue
        ks = [r['chunk_spp'] for r in p['rows']]
        ax.plot(ks, [100 * r['overhead'] for r in p['rows']], 'o-', label=f'{W} workers')
    ax.axhline(5, color='k', lw=0.8, ls='--')
    ax.set_xscale('log', base=2)
    ax.set_yscale('log')
    ax.axvline(proj['rule_chunk_spp'], color='grey', lw=0.8, ls=':')
    ax.set_xlabel('samples per pixel of one chunk (a task); dotted: the rule\'s chunk')
    ax.set_ylabel('overhead over ideal scaling (%)')
    ax.set_title('1000² Sponza reference, 16,384 spp: projected from this machine', fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3, which='both')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


SWEEP = dict(accuracies=(0.4, 0.2, 0.1), hemisphere_samples=(256,), splat_spp=(2,),
             emitter_samples=(4,), path_spp=(4, 8, 16, 32, 64, 128), reference_spp=4096,
             denoised=False)


def _sweep_once(where: str | None) -> dict:
    from mi_splat.evaluation import sweep
    t = time.perf_counter()
    r = sweep.run_sweep(ROOT / 'scenes' / 'cornell_box.xml', 128, sweep.SweepConfig(**SWEEP),
                        show_progress=False, cluster=where)
    return {'wall': time.perf_counter() - t, 'rows': [
        {k: row.get(k) for k in ('method', 'accuracy', 'spp', 'relmse', 'seconds', 'worker')}
        for row in r.rows], 'speedups': {row['accuracy']: row['speedup']
                                         for row in r.speedups()}}


def sweep_compare(repeats: int) -> dict:
    """The sweep in this process (2 cores), on ``local:1`` (one worker with
    both cores), in a process on one core (under ``taskset -c 0``, the
    shape of each ``local:2`` worker) and on ``local:2`` (two one-core
    workers), in turn, ``repeats`` times each: its relMSE column, and its
    speedups against the run-to-run spread of a process of the workers'
    shape."""
    out = {'runs': []}
    for _ in range(repeats):
        for where in (None, 'local:1', 'one core', 'local:2'):
            if where == 'one core':
                done = subprocess.run(['taskset', '-c', '0', sys.executable, __file__, '--part',
                                       'sweep-once'], capture_output=True, text=True, check=True,
                                      cwd=ROOT)
                run = json.loads(done.stdout.strip().splitlines()[-1])
            else:
                run = _sweep_once(where)
            out['runs'].append({'where': where or 'this process', **run})
            print(f'sweep {where or "this process"}: {run["wall"]:.1f} s, speedups '
                  + ', '.join(f'a={a}: {v:.1f}x' for a, v in run['speedups'].items()),
                  flush=True)
    return out


def animation_compare() -> dict:
    """Sponza's walkthrough at 128^2: the sequential progressive walkthrough
    (100 new records a frame) against the frozen cache built over the key
    frames, its frames rendered here and on ``local:2``: flicker of the
    indirect light (at 64 px), seconds, and the largest difference between
    the frames rendered here and on the cluster; the flicker of converged
    ``path`` renders of the same frames (256 spp) beside them."""
    import mitsuba as mi
    import numpy as np

    from mi_splat.walkthrough import (CameraPath, Walkthrough, animation, downsample,
                                      flicker, path_flicker)
    path = CameraPath.load(ROOT / 'scenes' / 'sponza_walkthrough.json')
    params = {'type': 'radiance_cache_splat', 'accuracy': 0.3,
              'experimental': 'direct_supersampling=1'}
    res, small = 128, 64

    def flick(frames):
        return flicker([downsample(f.indirect, small) for f in frames])
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        scene = mi.load_file(str(SCENE), res=res)
        walk = Walkthrough(scene, path, mi.load_dict(params), max_new_records=100)
        t = time.perf_counter()
        seq = list(walk.run())
        out['sequential'] = {'seconds': time.perf_counter() - t, 'flicker': flick(seq),
                             'frames': len(seq)}
        out['path_flicker'] = path_flicker(scene, path, path.times(), 256, small,
                                           show_progress=False)
        del walk, scene
        frozen = {}
        for where in (None, 'local:2'):
            t = time.perf_counter()
            a = animation(str(SCENE), path, pathlib.Path(tmp) / str(where), res=res,
                          integrator_params=params, cluster=where, show_progress=False)
            frozen[where] = a
            out[f'frozen_{where or "here"}'] = {
                'seconds': time.perf_counter() - t, 'cache_s': a.seconds['cache'],
                'frames_s': a.seconds['frames'], 'flicker': flick(a.frames),
                'records': a.records, 'covered_min': min(f.stats['covered'] for f in a.frames)}
        out['max_abs_diff'] = float(max(np.max(np.abs(x.rgb - y.rgb)) for x, y in
                                        zip(frozen[None].frames, frozen['local:2'].frames)))
    print(json.dumps(out, indent=1), flush=True)
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--spp', type=int, default=4096)
    p.add_argument('--repeats', type=int, default=2)
    p.add_argument('--json', default=str(ROOT / 'benchmarks' / 'results' / 'cluster.json'))
    p.add_argument('--skip-throughput', action='store_true')
    p.add_argument('--part', choices=('reference', 'sweep', 'animation', 'sweep-once'),
                   default='reference',
                   help='reference: items 1-3 above; sweep: the sweep in this process and on '
                        'local:2, --repeats times each; animation: the frozen cache against '
                        'the sequential walkthrough')
    args = p.parse_args()
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    if args.part == 'sweep-once':       # (one in-process sweep, for sweep_compare)
        print(json.dumps(_sweep_once(None), default=str))
        return
    if args.part != 'reference':
        out = sweep_compare(args.repeats) if args.part == 'sweep' else animation_compare()
        file = pathlib.Path(args.json)
        file.with_name(f'{file.stem}_{args.part}.json').write_text(
            json.dumps(out, indent=1, default=str))
        return
    results = {'spp': args.spp, 'res': RES}
    if args.skip_throughput and pathlib.Path(args.json).exists():
        old = json.loads(pathlib.Path(args.json).read_text())
        results.update({k: old[k] for k in ('throughput', 'two_over_one') if k in old})
    if not args.skip_throughput:
        results['throughput'] = rows = throughput(args.spp, args.repeats)
        one = next(r for r in rows if r['config'] == 'one-core worker')
        two = next(r for r in rows if r['config'] == 'two one-core workers')
        results['two_over_one'] = one['wall'] / two['wall']
        print(f'two one-core workers: {results["two_over_one"]:.2f}x the throughput of one '
              '(bar 1.8x)')
    report = ROOT / 'benchmarks' / 'results' / 'cluster_report.html'
    report.parent.mkdir(parents=True, exist_ok=True)
    m = results['inputs'] = inputs(report)
    print(json.dumps({k: v for k, v in m.items()}, indent=1, default=str))
    proj = results['model'] = model(m)
    for W, pr in proj.items():
        if not isinstance(W, int):
            continue
        r = pr['rule']
        print(f'{W:4d} workers: ideal {pr["ideal"]:.1f} s; chunks under 5%: '
              f'{pr["under_5pct"]} spp; the rule\'s {r["chunk_spp"]} spp ({r["chunks"]} '
              f'chunks): {r["wall"]:.1f} s, {100 * r["overhead"]:.1f}% over')
    chart(proj, ROOT / 'docs' / 'charts' / 'cluster_scaling.png')
    pathlib.Path(args.json).write_text(json.dumps(results, indent=1, default=str))


if __name__ == '__main__':
    main()
