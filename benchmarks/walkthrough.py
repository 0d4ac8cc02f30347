"""Benchmark: a progressive walkthrough of Sponza (paper, Section 6.2).

    ./run.sh bench-walkthrough [--res 512] [--accuracy 0.5] [--max-new-records 100]

Renders scenes/sponza_walkthrough.json twice with one persistent cache and at
most 100 new records per frame (the paper's Sam session: 512 x 512, accuracy
0.5): the first pass fills the cache, the second finds it nearly full, a
third replays the path with no new records allowed.  Reports frames per
second while filling, for frames that needed no new record, and for the
replay (the first frame, which compiles the kernels, apart), median stage
times per frame, and the flicker
of the indirect light against converged `path` renders of the same frames.
Paper: 5 fps filling, 32 fps full (Sam, 63K triangles, a 2005 GPU).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

import mitsuba as mi

from equal_error import machine

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--variant', default='llvm_ad_rgb')
    p.add_argument('--res', type=int, default=512)
    p.add_argument('--accuracy', type=float, default=0.5)
    p.add_argument('--max-new-records', type=int, default=100)
    p.add_argument('--hemisphere-samples', type=int, default=1024)
    p.add_argument('--emitter-samples', type=int, default=1)
    p.add_argument('--direct-supersampling', type=int, default=1,
                   help='direct-light camera rays per sample (1: the frame rate first)')
    p.add_argument('--reference-spp', type=int, default=256)
    p.add_argument('--reference-res', type=int, default=64)
    args = p.parse_args(argv)

    mi.set_variant(args.variant)
    import mi_splat  # noqa: F401
    from mi_splat.progress import progress
    from mi_splat.walkthrough import (CameraPath, Walkthrough, downsample, flicker,
                                      path_flicker)

    scene = mi.load_file(str(ROOT / 'scenes' / 'sponza.xml'), res=args.res)
    path = CameraPath.load(ROOT / 'scenes' / 'sponza_walkthrough.json')
    integ = mi.load_dict({'type': 'radiance_cache_splat', 'accuracy': args.accuracy,
                          'hemisphere_samples': args.hemisphere_samples,
                          'emitter_samples': args.emitter_samples,
                          'experimental': f'direct_supersampling={args.direct_supersampling}'})
    walk = Walkthrough(scene, path, integ, max_new_records=args.max_new_records)
    times = path.times()
    t0 = time.perf_counter()
    first = walk.frame(times[0])
    print(f'machine: {machine()}')
    print(f'first frame (compiles the kernels): {time.perf_counter() - t0:.2f} s')
    frames = [first]
    for t in progress(list(times[1:]) + list(times), desc='frames', total=2 * len(times) - 1):
        frames.append(walk.frame(t))
    filling = [f for f in frames[1:] if f.stats['new_records'] > 0]
    full = [f for f in frames[1:] if f.stats['new_records'] == 0]
    # A third pass with the cache as the first two left it and no new records
    # (any sample still uncovered takes the hole-filling estimate)
    walk.max_new_records = 0
    replay = [walk.frame(t) for t in progress(times, desc='replay', total=len(times))]

    def summary(group):
        if not group:
            return None
        secs = [f.stats['seconds'] for f in group]
        stages = {k: statistics.median(f.stats['stage_seconds'][k] for f in group)
                  for k in group[0].stats['stage_seconds']}
        return {'frames': len(group), 'fps': len(group) / sum(secs),
                'median_frame_s': statistics.median(secs), 'stage_median_s': stages}

    size = args.reference_res
    ours = flicker([downsample(f.indirect, size) for f in frames[len(times):]])
    result = {'machine': machine(), 'scene': 'sponza', 'res': args.res,
              'accuracy': args.accuracy, 'max_new_records': args.max_new_records,
              'frames_per_pass': len(times), 'filling': summary(filling), 'full': summary(full),
              'replay': summary(replay),
              'replay_covered_min': min(f.stats['covered'] for f in replay),
              'records': frames[-1].stats['records'],
              'frames_to_fill': 1 + len(filling),
              'flicker_full_cache': ours,
              'flicker_path': path_flicker(scene, path, times, args.reference_spp, size),
              'per_frame': [f.stats for f in frames]}
    out = ROOT / 'benchmarks' / 'results' / f'walkthrough_sponza_{args.res}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))

    print(f'Sponza {args.res}x{args.res}, a = {args.accuracy}, at most '
          f'{args.max_new_records} new records per frame, {len(times)} frames per pass')
    for name in ('filling', 'full', 'replay'):
        s = result[name]
        if s is None:
            print(f'  {name}: no frames')
            continue
        stages = ', '.join(f'{k} {v * 1e3:.1f}' for k, v in s['stage_median_s'].items()
                           if v > 5e-4 and k != 'total')
        print(f'  {name:8s} {s["frames"]:3d} frames, {s["fps"]:5.1f} fps '
              f'(median {s["median_frame_s"] * 1e3:.0f} ms; stages ms: {stages})')
    print(f'  (full: frames of passes 1-2 that needed no new record; replay: pass 3 with no '
          f'new records allowed, covered >= {result["replay_covered_min"]:.3f})')
    print(f'  records at the end: {result["records"]}; frames with new records: {len(filling)}')
    print(f'  flicker of the indirect light (full cache, {size}^2): {ours:.4f}; '
          f'path at {args.reference_spp} spp: {result["flicker_path"]:.4f}')
    print('  paper (Sam, Quadro FX 3400): 5 fps filling, 32 fps full')
    print(f'wrote {out.relative_to(ROOT)}')
    return result


if __name__ == '__main__':
    main()
