"""Big films: the time per sample against ``path``, where the seconds go,
and whether the largest films finish, and in how much memory.

    python benchmarks/big_images.py [--sizes 2000,4000] [--finish 8000,20000]

Cornell box at 1 spp (``scenes/cornell_box.xml``, the plugin's defaults):

* ``--sizes``: per size, in one process, two renders each of
  ``radiance_cache_splat`` and ``path`` (``max_depth=3``), alternating;
  the second of each is the one the issue's bar reads (its kernels are
  warm).  Prints the wall time, the time per sample and its ratio to
  ``path``'s, and how much of the wall time the stages account for
  (``stats['seconds']``, all but ``total`` and ``other``).
* ``--finish``: per size, one render in a process of its own, its wall
  time and the process's peak resident memory (``VmHWM``).

The issue's bars: at 4000^2 at most 3x ``path``'s time per sample, stages
at least 95% of the wall time at 2000^2 and 4000^2; 8000^2 under 16 GB;
20000^2 finishes.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENE = ROOT / 'scenes' / 'cornell_box.xml'


def _peak_bytes() -> int:
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmHWM:'):
                return int(line.split()[1]) * 1024
    return 0


def _timed(render):
    from mi_splat.evaluation.timing import timed
    return timed(render)[1]


def sizes(values):
    import mitsuba as mi
    import mi_splat  # noqa: F401
    for res in values:
        scene = mi.load_file(str(SCENE), res=res, spp=1)
        integ = scene.integrator()
        path = mi.load_dict({'type': 'path', 'max_depth': 3})
        for run in range(2):
            integ.clear_cache()
            ts = _timed(lambda: mi.render(scene, integrator=integ, spp=1))
            tp = _timed(lambda: mi.render(scene, integrator=path, spp=1))
            sec = integ.stats['seconds']
            staged = sum(v for k, v in sec.items() if k not in ('total', 'other'))
            n = res * res
            print(f'{res}^2, render {run + 1}: splat {ts:.2f} s ({ts / n * 1e6:.3f} us/sample), '
                  f'path {tp:.2f} s ({tp / n * 1e6:.3f}): {ts / tp:.2f}x; stages {staged:.2f} s '
                  f'= {staged / ts:.0%} of the wall time; bands {integ.stats["bands"]}, '
                  f'records {integ.stats["records"]}, direct_supersampling '
                  f'{integ.stats["direct_supersampling"]}, rays/sample '
                  f'{integ.stats["rays"] / n:.1f}', flush=True)
        print('  stages (s):', {k: round(v, 2) for k, v in sec.items() if v >= 0.005})


def finish(res: int):
    import mitsuba as mi
    import mi_splat  # noqa: F401
    scene = mi.load_file(str(SCENE), res=res, spp=1)
    base = _peak_bytes()
    s = _timed(lambda: mi.render(scene, spp=1))
    st = scene.integrator().stats
    print('RESULT ' + json.dumps({'res': res, 'seconds': s, 'peak': _peak_bytes(),
                                  'before': base, 'bands': st['bands'],
                                  'records': st['records']}))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--sizes', default='2000,4000')
    p.add_argument('--finish', default='8000,20000')
    p.add_argument('--child', type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    if args.child:
        finish(args.child)
        return
    if args.sizes:
        sizes([int(v) for v in args.sizes.split(',')])
    for res in [int(v) for v in args.finish.split(',')] if args.finish else []:
        out = subprocess.run([sys.executable, __file__, '--child', str(res)],
                             capture_output=True, text=True)
        line = next((ln for ln in out.stdout.splitlines() if ln.startswith('RESULT ')), None)
        if line is None:
            print(f'{res}^2: failed (exit {out.returncode}): {out.stderr.strip()[-400:]}')
            continue
        r = json.loads(line[7:])
        print(f'{res}^2, one render in a new process: {r["seconds"]:.1f} s, '
              f'{r["bands"]} bands, {r["records"]} records, peak resident '
              f'{r["peak"] / 2**30:.2f} GiB', flush=True)


if __name__ == '__main__':
    main()
