"""Records, time and error of radiance_cache_splat under settings one wants
to compare, on one scene, in one run.

    python benchmarks/levers.py --scene sponza_sun_sky --res 512 \
        "accuracy=0.1" "accuracy=0.1 normal_weight=0.5" "accuracy=0.1 min_cell=1"

Each configuration is a list of ``name=value`` plugin parameters
and internal settings (``mi_splat.settings.EXPERIMENTAL``, e.g. ``min_cell=X``,
the placement passes' last spacing in units of ``min_radius``).  Per
configuration: one compiling render, then two warm renders with fresh caches
(seeds 1 and 2); prints the records, the faster time, relMSE against the
cached ``path`` reference and relMSE less the reference's own noise
("net"), placement passes and the record stage's seconds; then over both
seeds the mean records and net error, the median time and time x net
error (a speedup over ``path`` at equal error goes as its inverse).  The tables of
docs/measurements.md ("Fewer records") come from this loop.  ``--scene
lawn``: a ground under a sun and a sky with 1,600 thin poles (cylinders,
one BSDF each), no reference (records, time and passes only): the case
where records pile up along thin features and placement needs many passes.
"""

import argparse
import ast
import pathlib

import mitsuba as mi
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def parse(config: str) -> dict:
    out = {}
    for item in config.split():
        name, value = item.split('=', 1)
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name] = value
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scene', default='sponza_sun_sky')
    p.add_argument('--res', type=int, default=512)
    p.add_argument('--spp', type=int, default=4)
    p.add_argument('--ref-spp', type=int, default=None,
                   help='reference spp (default 4096 up to 512^2, else 2048)')
    p.add_argument('configs', nargs='+')
    args = p.parse_args()
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat.settings import split_experimental
    from mi_splat.evaluation.metrics import relmse
    from mi_splat.evaluation.scenes import lawn
    from mi_splat.evaluation.timing import timed_render
    from mi_splat.reference import reference

    if args.scene == 'lawn':
        ref, scene = None, lawn(args.res)
    else:
        scene_file = ROOT / 'scenes' / f'{args.scene}.xml'
        ref_spp = args.ref_spp or (4096 if args.res <= 512 else 2048)
        ref = reference(scene_file, args.res, spp=ref_spp)
        scene = mi.load_file(str(scene_file), res=args.res)
    for config in args.configs:
        integ = mi.load_dict({'type': 'radiance_cache_splat',
                              **split_experimental(parse(config))})
        timed_render(scene, integ, args.spp, 0)
        times, nets, counts = [], [], []
        for seed in (1, 2):
            integ.clear_cache()
            img, secs = timed_render(scene, integ, args.spp, seed)
            times.append(secs)
            counts.append(integ.stats['records'])
            if ref is not None:
                nets.append(relmse(img, ref.image) - ref.noise())
        st = integ.stats
        error = '' if ref is None else \
            f"  relMSE {relmse(img, ref.image):.3e}  net {nets[-1]:.3e}"
        # over both seeds: mean records and net error, median time, their product
        mean = '' if ref is None else \
            (f"  | both seeds: records {np.mean(counts):.0f}, {np.median(times):.2f} s, "
             f"net {np.mean(nets):.3e}, time x net {np.median(times) * np.mean(nets):.3e}")
        print(f"{config:50s} records {st['records']:6d}  {min(times):.2f} s{error}"
              f"  passes {st['passes']}  record stage {st['seconds']['records']:.2f} s"
              f"  direct {st['seconds']['direct']:.2f} s{mean}", flush=True)


if __name__ == '__main__':
    main()
