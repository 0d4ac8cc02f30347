"""Command line: ``python -m mi_splat render SCENE.xml -o out.exr``."""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import sys


SCENE_HELP = ("a Mitsuba XML scene file, or an importable function 'package.module:function' "
              "that returns the scene dict")


def _parser():
    p = argparse.ArgumentParser(prog='python -m mi_splat',
                                description='Radiance Cache Splatting for Mitsuba 3')
    p.add_argument('--variant', default='llvm_ad_rgb',
                   help='Mitsuba variant (a JIT RGB variant, default llvm_ad_rgb)')
    sub = p.add_subparsers(dest='command', required=True)
    r = sub.add_parser('render', help='render a scene with radiance_cache_splat')
    r.add_argument('scene', help=SCENE_HELP)
    r.add_argument('-o', '--output', required=True,
                   help='output EXR (a tonemapped PNG is written beside it)')
    r.add_argument('--spp', type=int, help='samples per pixel (default: the scene\'s sampler)')
    r.add_argument('--res', type=int, help='resolution, for scenes with a "res" parameter')
    _integrator_options(r, exclude=('aovs',))
    r.add_argument('--seed', type=int, default=0)
    r.add_argument('--records', help='also save the record cache (.npz)')
    r.add_argument('--compare', action='store_true',
                   help='also render path at equal time and write <output>_vs_path.png '
                        '(both images, their error maps and relMSE against a cached '
                        'path reference)')
    r.add_argument('--ref-spp', type=int, default=1024,
                   help='samples per pixel of the reference for --compare')

    w = sub.add_parser('walkthrough', help='render a camera path progressively (Section 6.2)')
    w.add_argument('scene', help=SCENE_HELP)
    w.add_argument('--path', required=True, help='camera path (JSON: fps, fov, poses)')
    w.add_argument('-o', '--output', required=True,
                   help='video (.mp4 through ffmpeg; .gif, or .gif where ffmpeg is missing)')
    w.add_argument('--csv', help='per-frame CSV (default: beside the video)')
    w.add_argument('--res', type=int, help='resolution, for scenes with a "res" parameter')
    w.add_argument('--spp', type=int, default=1)
    w.add_argument('--fps', type=float, help='frames per second of the path (default: its own)')
    w.add_argument('--max-new-records', type=int, default=100,
                   help='records added per frame at most (default 100, as in the paper)')
    _integrator_options(w, exclude=('aovs',), experimental='direct_supersampling=1')
    w.add_argument('--reference-spp', type=int, default=256,
                   help='spp of the path renders the flicker is compared with (0: skip)')
    w.add_argument('--reference-res', type=int, default=64,
                   help='resolution at which flicker is measured (divides the image size)')
    w.add_argument('--frozen', action='store_true',
                   help='build the cache once over the path\'s key frames (saved beside the '
                        'video), then render every frame from it with no new record')
    w.add_argument('--cluster', metavar='ADDRESS',
                   help="with --frozen: the frames as tasks on a Dask cluster: 'local', "
                        "'local:N' or 'tcp://host:port'")
    w.add_argument('--frames-per-task', type=int, default=8, help='with --cluster (default 8)')
    w.add_argument('--compare-sequential', action='store_true',
                   help='with --frozen: also render the progressive walkthrough here and '
                        'report its flicker beside the frozen cache\'s')

    c = sub.add_parser('check', help="a scene library through radiance_cache_splat and path at "
                       'equal time: contact sheets and an index page')
    c.add_argument('targets', nargs='+', metavar='SCENE.xml|DIR')
    c.add_argument('-a', dest='search', action='append', default=[], metavar='SEARCH_DIR',
                   help='add a folder to the file resolver (as mitsuba -a)')
    c.add_argument('--res', type=int, default=128, help="the film's longer side (default 128)")
    c.add_argument('--spp', type=int, default=8)
    c.add_argument('--ref-spp', type=int, default=1024)
    c.add_argument('-o', '--out', default='out/check', help='folder of the sheets and index.md')
    c.add_argument('--json', action='store_true', help='print the rows as JSON')
    c.add_argument('--cluster', metavar='ADDRESS',
                   help="one task per scene on a Dask cluster: 'local', 'local:N' or "
                        "'tcp://host:port'")

    ref = sub.add_parser('reference', help='render (or find) a cached converged path reference')
    ref.add_argument('scene', help=SCENE_HELP)
    ref.add_argument('--res', type=int, required=True)
    ref.add_argument('--spp', type=int, default=2048)
    ref.add_argument('--max-depth', type=int, default=3)
    ref.add_argument('-o', '--output', help='also write the reference to this EXR')
    ref.add_argument('--cluster', metavar='ADDRESS',
                     help="render its passes on a Dask cluster: 'local', 'local:N' (N worker "
                          "processes) or a scheduler 'tcp://host:port' (the image is the same)")

    b = sub.add_parser('budget', help='split a render\'s error into measured parts (direct, '
                                      'records, edges, interpolation, reference)')
    b.add_argument('scene', help=SCENE_HELP)
    b.add_argument('--res', type=int, help='resolution, for scenes with a "res" parameter')
    b.add_argument('--spp', type=int, help='samples per pixel (default: the scene\'s sampler)')
    b.add_argument('--accuracy', type=float, help='accuracy a (default: the scene\'s)')
    b.add_argument('--ref-spp', type=int, default=4096, help='samples of the path reference')
    b.add_argument('--seed', type=int, default=1)
    b.add_argument('--json', action='store_true', help='print the budget as JSON')

    sw = sub.add_parser('sweep', help='speed against accuracy: splat and path, CSV and chart')
    sw.add_argument('scene', help=SCENE_HELP)
    sw.add_argument('--res', type=int, default=256)
    sw.add_argument('--out', default='out/sweep', help='output folder')
    sw.add_argument('--accuracy', default='0.4,0.3,0.2,0.15,0.1')
    sw.add_argument('--hemisphere-samples', default='256,1024')
    sw.add_argument('--splat-spp', default='1,4')
    sw.add_argument('--emitter-samples', default='4,16')
    sw.add_argument('--path-spp', default='4,8,16,32,64,128,256')
    sw.add_argument('--ref-spp', type=int, default=2048)
    sw.add_argument('--budget', action='store_true',
                    help='also measure the error budget of every splat configuration')
    sw.add_argument('--no-first', action='store_true',
                    help='skip the first render of each configuration in a new process')
    sw.add_argument('--cluster', metavar='ADDRESS',
                    help="one task per grid point on a Dask cluster, each timing the splat "
                         "and its worker's own path curve: 'local', 'local:N' or "
                         "'tcp://host:port'")
    return p


def _integrator_options(parser, exclude=(), experimental=None):
    """One option per documented parameter of the plugin, its type, choices
    and default from :data:`mi_splat.settings.DOCUMENTED` (unset: the
    scene's own integrator's value).  ``experimental``: this command's
    default for that parameter."""
    from . import settings
    for p in settings.DOCUMENTED:
        if p.name in exclude:
            continue
        default = experimental if p.name == 'experimental' and experimental else p.default
        first = re.split(r'\.\s+(?=[A-Z])', p.doc)[0].rstrip('.')
        kw = {'help': f'{first} (default {default!r})'.replace('%', '%%'), 'dest': p.name}
        flag = '--' + p.name.replace('_', '-')
        if p.kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        elif p.choices:
            parser.add_argument(flag, choices=p.choices, **kw)
        else:
            parser.add_argument(flag, type=p.kind, **kw)
    if experimental:
        parser.set_defaults(experimental=experimental)


def _integrator_overrides(args) -> dict:
    """The documented parameters given on the command line."""
    from . import settings
    return {p.name: getattr(args, p.name) for p in settings.DOCUMENTED
            if getattr(args, p.name, None) is not None}


def stage_line(stats: dict) -> str:
    """The stage times and the kernel log of a render, in two lines."""
    sec = stats['seconds']
    stages = ', '.join(f'{k} {v:.3f}' for k, v in sec.items() if k != 'total' and v >= 5e-4)
    j = stats['jit']
    return (f'seconds: {sec["total"]:.3f} total ({stages})\n'
            f'kernels: {j["compiled"]} compiled, {j["cached"]} from memory, {j["disk"]} from '
            f'disk, {j["launches"]} launches, {j["codegen_s"] + j["backend_s"]:.3f} s codegen '
            f'and compilation, {j["host_reads"]} host reads')


def _numbers(text, kind):
    return tuple(kind(v) for v in text.split(',') if v.strip())


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    import mitsuba as mi
    try:
        mi.set_variant(args.variant)
    except Exception as e:  # noqa: BLE001
        print(f'error: cannot set variant {args.variant!r}: {e}', file=sys.stderr)
        return 2
    if mi.variant().startswith('scalar'):
        print(f'error: variant {args.variant!r}: radiance_cache_splat needs a JIT variant '
              '(llvm_ad_rgb, cuda_ad_rgb)', file=sys.stderr)
        return 2
    import mi_splat  # noqa: F401  (registers the plugin)
    from mi_splat import threads
    threads.configure()         # (this process is the command's own: threads.py)
    scene = getattr(args, 'scene', None)
    if scene is not None and not pathlib.Path(scene).is_file():
        print(f'error: no scene file {scene}', file=sys.stderr)
        return 2
    output = getattr(args, 'output', None)
    if output is not None:
        folder = pathlib.Path(output).resolve().parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = folder / f'.mi_splat_write_test_{os.getpid()}'
            probe.write_bytes(b'')
            probe.unlink()
        except OSError as e:
            print(f'error: cannot write {output}: {e.strerror or e}', file=sys.stderr)
            return 2
    try:
        return {'render': _render, 'reference': _reference, 'sweep': _sweep,
                'walkthrough': _walkthrough, 'budget': _budget,
                'check': _check}[args.command](args)
    except (RuntimeError, ValueError, NotImplementedError, ConnectionError, ImportError) as e:
        # Mitsuba's parser and the plugin's checks: the first line says what is wrong
        lines = [line for line in str(e).splitlines() if line.strip()]
        print(f'error: {lines[-1] if lines else type(e).__name__}', file=sys.stderr)
        return 1


_APPENDERS = []      # (a Python appender must outlive its registration)


def _log_to_stderr():
    """Mitsuba's log on stderr (``--json``: stdout is the JSON alone)."""
    import mitsuba as mi

    class Appender(mi.Appender):
        def append(self, level, text):
            print(text, file=sys.stderr)

        def log_progress(self, progress, name, formatted, eta, ptr=None):
            pass
    logger = mi.logger()
    logger.clear_appenders()
    _APPENDERS.append(Appender())
    logger.add_appender(_APPENDERS[-1])


def _check(args) -> int:
    from . import check

    if args.json:
        _log_to_stderr()
    rows = check.run(args.targets, res=args.res, spp=args.spp, ref_spp=args.ref_spp,
                     search=args.search, out_dir=args.out, show_progress=not args.json,
                     cluster=args.cluster)
    if args.json:
        print(check.as_json(rows))
        return 0
    ok = [r for r in rows if r.status == 'ok']
    for r in rows:
        name = pathlib.Path(r.scene).name
        if r.status == 'ok':
            print(f'{name:48s} brightness {r.brightness:.3f}  relMSE {r.relmse:.2e} vs path '
                  f'{r.path_relmse:.2e} ({r.path_spp} spp)  blurred {r.blurred:.2e} vs '
                  f'{r.path_blurred:.2e}  -> {r.verdict}')
        else:
            print(f'{name:48s} {r.status}: {r.reason}')
    print(f'{sum(r.verdict == "splat" for r in ok)} of {len(ok)} rendered scenes won by the '
          f'splat at equal time; {len(rows) - len(ok)} not rendered; '
          f'index: {pathlib.Path(args.out) / "index.md"}')
    return 0


def _reference(args) -> int:
    from .io import write_exr
    from .reference import cached_reference

    img = cached_reference(args.scene, args.res, spp=args.spp, max_depth=args.max_depth,
                           cluster=args.cluster)
    if args.output:
        write_exr(args.output, img)
    print(f'reference {args.scene} at {args.res}: {args.spp} spp, mean {img.mean():.5f}')
    return 0


def _budget(args) -> int:
    from .evaluation.budget import measure
    from .reference import reference

    scene, integrator = _scene_and_integrator(args, accuracy=args.accuracy)
    spp = args.spp or scene.sensors()[0].sampler().sample_count()
    res = args.res if args.res is not None else int(scene.sensors()[0].film().size()[0])
    ref = reference(args.scene, res, spp=args.ref_spp, show_progress=not args.json)
    budget = measure(scene, integrator.parameters(), ref, spp, seed=args.seed)
    if args.json:
        print(json.dumps({'total': budget.total, 'parts': budget.parts,
                          'seconds': budget.seconds, 'steps': budget.steps,
                          'info': budget.info}, indent=2))
    else:
        print(f'{args.scene} at {res}, {spp} spp, accuracy {integrator.accuracy}: '
              f'{budget.info["records"]} records, {budget.seconds["render"]:.2f} s warm')
        print(budget.table())
    return 0


def _sweep(args) -> int:
    from . import named
    from .evaluation import sweep

    config = sweep.SweepConfig(
        accuracies=_numbers(args.accuracy, float),
        hemisphere_samples=_numbers(args.hemisphere_samples, int),
        splat_spp=_numbers(args.splat_spp, int),
        emitter_samples=_numbers(args.emitter_samples, int),
        path_spp=_numbers(args.path_spp, int), reference_spp=args.ref_spp,
        budget=args.budget, first=not args.no_first)
    result = sweep.run_sweep(args.scene, args.res, config, cluster=args.cluster)
    out = pathlib.Path(args.out)
    stem = f'{named.stem(args.scene)}_{args.res}'
    sweep.write_csv(result, out / f'{stem}.csv')
    sweep.plot(result, out / f'{stem}.png', title=f'{stem}: error against time')
    sweep.plot(result, out / f'{stem}_flip.png', title=f'{stem}: FLIP against time',
               metric='flip')
    print(sweep.summary(result))
    print(f'wrote {out / (stem + ".csv")}, {out / (stem + ".png")}, {out / (stem + "_flip.png")}')
    return 0


def _scene_and_integrator(args, **overrides):
    """The scene (at ``--res``) and its radiance_cache_splat integrator with
    the command line's overrides."""
    import mitsuba as mi

    from . import named, settings
    from .integrator import RadianceCacheSplatIntegrator

    scene = named.load(args.scene, args.res)
    integrator = scene.integrator()
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if not isinstance(integrator, RadianceCacheSplatIntegrator) or overrides:
        base = integrator.parameters() if isinstance(integrator, RadianceCacheSplatIntegrator) \
            else {}
        merged = {**base, **overrides}
        if base.get('experimental') and overrides.get('experimental'):
            merged['experimental'] = settings.format_experimental({
                **settings.parse_experimental(base['experimental']),
                **settings.parse_experimental(overrides['experimental'])})
        integrator = mi.load_dict({'type': 'radiance_cache_splat', **merged})
    return scene, integrator


def _render(args) -> int:
    import mitsuba as mi

    from .io import write_png
    from .settings import AOV_LAYERS

    scene, integrator = _scene_and_integrator(
        args, **_integrator_overrides(args), aovs=','.join(AOV_LAYERS))

    # Every layer as an AOV of the film, written by Mitsuba's own EXR writer
    image = mi.render(scene, integrator=integrator, seed=args.seed, spp=args.spp or 0)
    out = pathlib.Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    scene.sensors()[0].film().bitmap().write(str(out))
    png = out.with_suffix('.png')
    write_png(png, image.numpy()[..., :3])
    if args.records:
        integrator.cache.save(args.records)
    stats = integrator.stats
    print(f'{args.scene}: {image.shape[1]}x{image.shape[0]}, '
          f'{stats["samples"]} samples, accuracy {integrator.accuracy}')
    print(json.dumps(stats, indent=2, default=float))
    print(stage_line(stats))
    print(f'wrote {out} and {png}')
    if args.compare:
        _compare(args, scene, integrator, out.with_name(out.stem + '_vs_path.png'))
    return 0


def _compare(args, scene, integrator, path):
    """radiance_cache_splat against Mitsuba's path at equal (warm) time,
    both scored against a cached path reference: a side-by-side PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import mitsuba as mi

    from .evaluation.metrics import relmse, relmse_map
    from .evaluation.timing import timed_render
    from .io import to_srgb8
    from .reference import reference

    sensor = scene.sensors()[0]
    spp = args.spp or sensor.sampler().sample_count()
    res = int(sensor.film().size()[0])
    ref = reference(args.scene, res, spp=args.ref_spp)
    integrator.clear_cache()                    # warm, but placing every record again
    ours, t_ours = timed_render(scene, integrator, spp, args.seed + 1)
    ours = ours[..., :3]
    path_int = mi.load_dict({'type': 'path', 'max_depth': integrator.max_depth})
    timed_render(scene, path_int, 1, 0)         # compile
    _, t1 = timed_render(scene, path_int, 4, 0)
    path_spp = max(1, int(round(4 * t_ours / t1)))
    theirs, t_path = timed_render(scene, path_int, path_spp, args.seed + 2)
    rows = [('radiance_cache_splat', ours, t_ours, f'{spp} spp'),
            ('path', theirs, t_path, f'{path_spp} spp')]
    fig, axes = plt.subplots(2, 2, figsize=(8, 8.4))
    for col, (name, img, secs, what) in enumerate(rows):
        e = relmse(img, ref.image)
        axes[0, col].imshow(to_srgb8(img))
        axes[0, col].set_title(f'{name}, {what}: {secs:.2f} s\nrelMSE {e:.2e}', fontsize=9)
        axes[1, col].imshow(relmse_map(img, ref.image), cmap='magma', vmin=0, vmax=0.05)
        axes[1, col].set_title('relative squared error (0 to 0.05)', fontsize=9)
        print(f'{name}: {what}, {secs:.2f} s warm, relMSE {e:.3e}')
    print(f'(the {args.ref_spp}-spp reference\'s own noise: relMSE {ref.noise():.1e})')
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f'{pathlib.Path(args.scene).name} at {res}^2, equal time, against '
                 f'{args.ref_spp}-spp path', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(f'wrote {path}')


def _walkthrough(args) -> int:
    import csv

    from .io import to_srgb8, write_video
    from .walkthrough import CameraPath, Walkthrough, animation, downsample, flicker, \
        path_flicker

    path = CameraPath.load(args.path)
    if args.cluster and not args.frozen:
        raise ValueError('walkthrough: --cluster renders a frozen cache\'s frames: add --frozen')
    scene, integrator = _scene_and_integrator(args, **_integrator_overrides(args))
    times = path.times(args.fps)

    def sequential():
        walk = Walkthrough(scene, path, integrator, max_new_records=args.max_new_records,
                           spp=args.spp)
        return list(walk.run(times, progress=True))
    report = {}
    if args.frozen:
        params = {'type': 'radiance_cache_splat', **integrator.parameters()}
        anim = animation(args.scene, path, pathlib.Path(args.output).parent, res=args.res,
                         integrator_params=params, spp=args.spp, times=times,
                         frames_per_task=args.frames_per_task, cluster=args.cluster,
                         scene=scene)
        frames = anim.frames
        report.update(key_frames=anim.key_frames, cache_records=anim.records,
                      cache_s=anim.seconds['cache'], frames_s=anim.seconds['frames'])
    else:
        frames = sequential()
    rows = []
    for i, frame in enumerate(frames):
        st = frame.stats
        rows.append({'frame': i, 'time': st['time'], 'seconds': st['seconds'],
                     'new_records': st['new_records'], 'records': st['records'],
                     'covered': st['covered'],
                     **{f'{k}_s': v for k, v in st['stage_seconds'].items()}})
    video = write_video(args.output, [to_srgb8(f.rgb) for f in frames], args.fps or path.fps)
    csv_path = pathlib.Path(args.csv) if args.csv else video.with_suffix('.csv')
    with open(csv_path, 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    indirect = [f.indirect for f in frames]

    # Temporal stability: frame-to-frame change of the indirect light
    size = args.reference_res
    h, w = indirect[0].shape[:2]
    if w % size or h % (w // size):
        size = w          # not a divisor: measure at full resolution
    ours = flicker([downsample(f, size) for f in indirect])
    report.update(frames=len(rows), flicker_splat=ours)
    if args.frozen and args.compare_sequential:
        integrator.clear_cache()
        report['flicker_sequential'] = flicker([downsample(f.indirect, size)
                                                for f in sequential()])
    if args.reference_spp > 0:
        report['flicker_path'] = path_flicker(scene, path, times, args.reference_spp, size)
        report['flicker_ratio'] = ours / max(report['flicker_path'], 1e-30)
    seconds = [r['seconds'] for r in rows[1:]] or [rows[0]['seconds']]
    filling = [r['seconds'] for r in rows[1:] if r['new_records'] > 0]
    full = [r['seconds'] for r in rows[1:] if r['new_records'] == 0]
    report.update({'median_frame_s': float(sorted(seconds)[len(seconds) // 2]),
                   'fps_filling': len(filling) / sum(filling) if filling else None,
                   'fps_full': len(full) / sum(full) if full else None,
                   'records': rows[-1]['records'], 'covered_last': rows[-1]['covered']})
    print(json.dumps(report, indent=2))
    print(f'wrote {video} and {csv_path}')
    return 0
