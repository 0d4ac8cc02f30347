"""The paper's Table 1, re-measured: Sibenik (a = 0.15) and Sponza (a = 0.1)
at 1000 x 1000 with radiance_cache_splat, against `path` at equal error.

    ./run.sh bench-table1 [--res 1000] [--spp 4] [--emitter-samples 16]

Each scene runs benchmarks/equal_error.py in this process (same machine, same
run); the table compares with the paper's figures (Radiance and the paper's
GPU renderer, NVIDIA Quadro FX 3400 and a 3.6 GHz Pentium 4, 2005).
"""

import argparse
import json
import pathlib

from equal_error import add_render_arguments, main as equal_error

RESULTS = pathlib.Path(__file__).resolve().parent / 'results'
PAPER = {'sibenik': {'triangles': '80K', 'accuracy': 0.15, 'radiance_s': 425, 'paper_s': 14.3},
         'sponza': {'triangles': '66K', 'accuracy': 0.1, 'radiance_s': 645, 'paper_s': 13.7}}


def main():
    p = add_render_arguments(argparse.ArgumentParser(description=__doc__.split('\n')[0]))
    p.add_argument('--reuse', action='store_true',
                   help='build the table from results/<scene>_<res>_a<a>.json of earlier '
                        'runs of equal_error.py where they exist')
    args = p.parse_args()
    results = {}
    for scene, paper in PAPER.items():
        saved = RESULTS / f"{scene}_{args.res}_a{paper['accuracy']}.json"
        if args.reuse and saved.exists():
            results[scene] = json.loads(saved.read_text())
            continue
        optional = [(f'--{k.replace("_", "-")}', str(v)) for k, v in
                    (('emitter_samples', args.emitter_samples),
                     ('hemisphere_samples', args.hemisphere_samples)) if v is not None]
        results[scene] = equal_error([
            '--scene', scene, '--res', str(args.res), '--accuracy', str(paper['accuracy']),
            '--spp', str(args.spp), '--runs', str(args.runs), '--ref-spp', str(args.ref_spp),
            '--path-spp', args.path_spp, *[x for pair in optional for x in pair]])
    rows = ['| | Sibenik | Sponza |', '|---|---|---|']

    def row(name, fn):
        rows.append(f'| {name} | ' + ' | '.join(fn(s, results[s], PAPER[s]) for s in PAPER)
                    + ' |')

    row('triangles (paper / ours)', lambda s, r, p: f"{p['triangles']} / {tri(s)}")
    row('accuracy a', lambda s, r, p: f"{p['accuracy']}")
    row('records', lambda s, r, p: f"{r['records']}")
    for stage in ('gbuffer', 'pick', 'records', 'splat', 'direct'):
        row(f'{stage} (s)', lambda s, r, p, st=stage: f"{r['stage_seconds'][st]:.2f}")
    row('total, warm (s)', lambda s, r, p: f"{r['seconds']:.2f}")
    row('relMSE (reference noise)',
        lambda s, r, p: f"{r['relmse']:.2e} ({r['reference_noise']:.1e})")
    row('error budget: direct / records / edges / interpolation', lambda s, r, p: ' / '.join(
        f"{r['budget']['parts'][k]:.1e}" for k in ('direct', 'records', 'edges', 'interpolation'))
        if r.get('budget') else '-')
    row('`path` at equal (net) relMSE (s)', lambda s, r, p: f"{r['path_equal_error_s']:.1f}")
    row('speedup over `path`', lambda s, r, p: f"{r['speedup']:.1f}x")
    row('paper: Radiance (s)', lambda s, r, p: f"{p['radiance_s']}")
    row('paper: their renderer (s)', lambda s, r, p: f"{p['paper_s']}")
    row('paper: speedup over Radiance', lambda s, r, p: f"{p['radiance_s'] / p['paper_s']:.1f}x")
    table = '\n'.join(rows)
    print('\n' + table)
    out = RESULTS / f'table1_{args.res}.json'
    out.write_text(json.dumps({'results': results, 'table': table}, indent=2))


def tri(scene):
    import mitsuba as mi
    if mi.variant() is None:
        mi.set_variant('llvm_ad_rgb')
    path = pathlib.Path(__file__).resolve().parents[1] / 'scenes' / 'meshes' / f'{scene}.ply'
    return f'{mi.load_dict({"type": "ply", "filename": str(path)}).face_count() / 1000:.0f}K'


if __name__ == '__main__':
    main()
