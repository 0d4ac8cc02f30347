"""Equal-error benchmark: radiance_cache_splat against `path` on one scene.

    python benchmarks/equal_error.py --scene cornell_box [--res 1000] [--accuracy 0.15]

Renders ``scenes/<scene>.xml`` with ``radiance_cache_splat`` (warm: the first
render compiles the kernels and is reported apart; then the median of
``--runs`` renders, each from an empty cache) and prints the time per stage,
records, rays cast and rays per second, and the render's error budget
(:mod:`mi_splat.evaluation.budget`).  It then renders Mitsuba's ``path``
(``max_depth=3``) at increasing sample counts, times each warm, scores both
against a converged ``path`` reference (two cached halves, see
``mi_splat.reference``), subtracts the reference's own noise from every
relMSE, and interpolates, on path's log-log error/time curve, the time path
needs to reach the splat image's error.  Both are also timed on their first
render in a new process (:mod:`mi_splat.evaluation.first`), with the
kernels on disk and with an empty kernel cache (``--no-first`` skips it).
Results go to stdout and to
``benchmarks/results/<scene>_<res>_a<accuracy>.json``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics

import drjit as dr
import mitsuba as mi

ROOT = pathlib.Path(__file__).resolve().parents[1]


def machine():
    import os
    cpu = platform.processor() or platform.machine()
    try:
        for line in open('/proc/cpuinfo'):
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{cpu}, {os.cpu_count()} cores, {mi.variant()}, Mitsuba {mi.__version__}, ' \
           f'Dr.Jit {dr.__version__}'


def commit():
    """The project's commit (with ``+`` where the work tree differs from it)."""
    import subprocess
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return head + ('+' if dirty else '')


def add_render_arguments(p):
    """The settings shared by this benchmark and table1.py."""
    p.add_argument('--res', type=int, default=1000)
    p.add_argument('--spp', type=int, default=4)
    p.add_argument('--emitter-samples', type=int, default=None,
                   help='default: the scene\'s (or the plugin\'s)')
    p.add_argument('--hemisphere-samples', type=int, default=None,
                   help='default: the scene\'s (or the plugin\'s)')
    p.add_argument('--runs', type=int, default=3)
    p.add_argument('--ref-spp', type=int, default=2048)
    p.add_argument('--no-budget', action='store_true', help='skip the error budget')
    p.add_argument('--path-spp', default='8,16,32,64,128,256')
    p.add_argument('--oidn-spp', default=None,
                   help='spp of path + OIDN (default: --path-spp); needs the denoise extra')
    p.add_argument('--no-first', action='store_true',
                   help='skip the first renders in new processes')
    return p


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scene', default='cornell_box')
    p.add_argument('--variant', default='llvm_ad_rgb')
    p.add_argument('--accuracy', type=float, default=0.15)
    p.add_argument('--radiance-accuracy', type=float, default=None,
                   help='radiance records (glossy scenes); default: the plugin\'s')
    p.add_argument('--hsh-order', default=None, help="'auto' or an order")
    args = add_render_arguments(p).parse_args(argv)

    mi.set_variant(args.variant)
    import mi_splat  # noqa: F401
    from mi_splat.evaluation import denoise
    from mi_splat.evaluation.budget import measure
    from mi_splat.evaluation.metrics import equal_error_time, relmse
    from mi_splat.evaluation.timing import timed_render
    from mi_splat.reference import load_scene, reference

    scene_file = ROOT / 'scenes' / f'{args.scene}.xml'
    print(f'machine: {machine()}')
    print(f'reference: path max_depth=3, {args.ref_spp} spp (cached)', flush=True)
    reference_pair = reference(scene_file, args.res, spp=args.ref_spp)
    ref, noise = reference_pair.image, reference_pair.noise()
    scene = load_scene(scene_file, args.res)

    def net(err):
        """relMSE less the reference's noise (floored: a render cannot be
        scored more finely than that)."""
        return max(err - noise, 0.05 * noise)

    # ------------------------- radiance_cache_splat -------------------------
    glossy = {}
    if args.radiance_accuracy is not None:
        glossy['radiance_accuracy'] = args.radiance_accuracy
    if args.hsh_order is not None:
        glossy['hsh_order'] = args.hsh_order if args.hsh_order == 'auto' else int(args.hsh_order)
    params = {'type': 'radiance_cache_splat', **scene.integrator().parameters(),
              'accuracy': args.accuracy, **glossy}
    if args.emitter_samples is not None:
        params['emitter_samples'] = args.emitter_samples
    if args.hemisphere_samples is not None:
        params['hemisphere_samples'] = args.hemisphere_samples
    from mi_splat.settings import split_experimental
    params = split_experimental(params)
    integ = mi.load_dict(params)
    _, cold = timed_render(scene, integ, args.spp, seed=0)
    runs = []
    for i in range(args.runs):
        integ.clear_cache()
        img, secs = timed_render(scene, integ, args.spp, seed=1 + i)
        runs.append((secs, relmse(img, ref), dict(integ.stats), 1 + i))
    runs.sort(key=lambda r: r[0])
    secs, err, stats, seed = runs[len(runs) // 2]
    stage = {k: statistics.median(r[2]['seconds'][k] for r in runs)
             for k in stats['seconds']}

    # The budget of that very render (same seed: the same image)
    budget = None if args.no_budget else measure(scene, params, reference_pair, args.spp,
                                                 seed=seed)

    # ------------------------------- path ------------------------------------
    path = mi.load_dict({'type': 'path', 'max_depth': 3})
    timed_render(scene, path, 1, seed=0)  # compile
    curve = []
    for spp in [int(s) for s in args.path_spp.split(',')]:
        img, t = timed_render(scene, path, spp, seed=spp)
        curve.append((t, relmse(img, ref), spp))
    t_equal = equal_error_time([(c[0], net(c[1])) for c in curve], net(err))

    # ---------------------------- path + OIDN --------------------------------
    oidn, t_oidn = [], None
    if denoise.available():
        denoise.path_denoised(scene, 1, seed=0)  # compile
        for spp in [int(s) for s in (args.oidn_spp or args.path_spp).split(',')]:
            img, t = denoise.path_denoised(scene, spp, seed=spp)
            oidn.append((t, relmse(img, ref), spp))
        t_oidn = equal_error_time([(c[0], net(c[1])) for c in oidn], net(err))

    # --------------------- first renders, new processes ----------------------
    first = None
    if not args.no_first:
        from mi_splat.evaluation.first import first_renders
        first = first_renders(scene_file, args.res, args.spp, params)

    result = {
        'scene': args.scene, 'machine': machine(), 'commit': commit(), 'res': args.res, 'accuracy': args.accuracy, 'spp': args.spp,
        'emitter_samples': integ.settings.emitter_samples, 'hemisphere_samples': stats['hemisphere_samples'],
        'first_render_s': cold, 'seconds': secs, 'stage_seconds': stage,
        'records': stats['records'], 'radiance_records': stats['radiance_records'],
        'harmonics': stats['harmonics'], **glossy,
        'passes': stats['passes'], 'rays': stats['rays'],
        'rays_per_s': stats['rays'] / secs, 'splat_pairs': stats['splat_pairs'],
        'lights': stats['lights'],
        'relmse': err, 'reference_noise': noise, 'relmse_net': net(err),
        'budget': budget.to_dict() if budget else None,
        'path_curve': [{'spp': c[2], 'seconds': c[0], 'relmse': c[1], 'relmse_net': net(c[1])}
                       for c in curve],
        'path_equal_error_s': t_equal, 'speedup': t_equal / secs,
        'oidn_curve': [{'spp': c[2], 'seconds': c[0], 'relmse': c[1], 'relmse_net': net(c[1])}
                       for c in oidn],
        'oidn_equal_error_s': t_oidn, 'speedup_oidn': t_oidn / secs if t_oidn else None,
        'first_render': first, 'jit': stats['jit'],
    }
    tag = f'_ra{args.radiance_accuracy}' if args.radiance_accuracy is not None else ''
    out = ROOT / 'benchmarks' / 'results' / f'{args.scene}_{args.res}_a{args.accuracy}{tag}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))

    print(f'\nradiance_cache_splat, {args.scene} {args.res}x{args.res}, a = {args.accuracy}, '
          f'{args.spp} spp x {integ.settings.emitter_samples} emitter samples, '
          f'{stats["hemisphere_samples"]} rays per record')
    print(f'  first render in this process (compiles its kernels): {cold:.2f} s')
    if first:
        print(f'  first render in a new process: {first["splat"]["disk"]:.2f} s with the kernels '
              f'on disk, {first["splat"]["empty"]:.2f} s with an empty kernel cache '
              f'({first["splat"]["compiled"]} kernels compiled)')
    print(f'  warm render, median of {args.runs}:       {secs:.2f} s')
    for k, v in stage.items():
        if k != 'total':
            print(f'    {k:<10s} {v:7.3f} s')
    print(f'  records {stats["records"]}, passes {stats["passes"]}, '
          f'record-sample pairs in tiles {stats["splat_pairs"] / 1e6:.1f} M')
    if stats['radiance_records']:
        h = stats['harmonics']
        print(f'  radiance records {stats["radiance_records"]} (HSH order {h["order"]}, '
              f'{h["coefficients"]} coefficients x RGB), pairs: {h["flat_pairs"] / 1e6:.2f} M '
              f'flat, {h["tilted_pairs"] / 1e6:.2f} M tilted; materials {h["materials"]}')
    print(f'  rays {stats["rays"] / 1e6:.1f} M, {stats["rays"] / secs / 1e6:.1f} M rays/s')
    print('  lights: ' + ', '.join(f"{l['emitter']} ({l['type']}) {l['route']}"
                                   for l in stats['lights']))
    print(f'  relMSE {err:.2e}; the reference\'s own noise {noise:.2e}; net {net(err):.2e}')
    if budget:
        print('  error budget (relMSE, measured by controlled re-renders):')
        print('    ' + budget.table().replace('\n', '\n    '))
    print('\npath max_depth=3 (warm):')
    for t, e, spp in curve:
        print(f'  {spp:5d} spp  {t:7.2f} s  relMSE {e:.2e}  net {net(e):.2e}')
    if first:
        print(f'  first render in a new process ({args.spp} spp): {first["path"]["disk"]:.2f} s '
              f'with its kernel on disk, {first["path"]["empty"]:.2f} s with an empty cache')
    print(f'  time to reach net relMSE {net(err):.2e}: {t_equal:.1f} s  ->  '
          f'equal-error speedup {t_equal / secs:.1f}x (warm)')
    if oidn:
        print('\npath + OIDN (aov guides: albedo, normal; render and denoiser timed):')
        for t, e, spp in oidn:
            print(f'  {spp:5d} spp  {t:7.2f} s  relMSE {e:.2e}  net {net(e):.2e}')
        print(f'  time to reach net relMSE {net(err):.2e}: {t_oidn:.1f} s  ->  '
              f'equal-error speedup {t_oidn / secs:.1f}x (warm)'
              + ('  (extrapolated: beyond the measured range)'
                 if net(err) < min(net(c[1]) for c in oidn) else ''))
    else:
        print('\npath + OIDN: pyoidn not installed (pip install -e .[denoise])')
    print(f'\nwrote {out.relative_to(ROOT)}')
    return result


if __name__ == '__main__':
    main()
