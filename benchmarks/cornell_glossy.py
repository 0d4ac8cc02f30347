"""Benchmark: the glossy Cornell box (Phong-20 back wall) at 1000 x 1000 with
the paper's settings (Section 6.1: HSH order 10, accuracy 0.25 for both
irradiance and radiance records), against `path` at equal error.

    ./run.sh bench-glossy [--res 1000] [--hsh-order 10|auto] [--runs 3]
    python benchmarks/cornell_glossy.py --chart RESULT.json OUT.png   (redraw)

Prints the irradiance and radiance record counts and splat times next to the
paper's (3023 and 869 records, 66 ms and 936 ms of splatting, 12.18 s in
all, on a 2005 GPU) and writes benchmarks/results/cornell_glossy_*.json.
"""

import json
import pathlib
import sys

from equal_error import main

ROOT = pathlib.Path(__file__).resolve().parents[1]

PAPER = {'records': 3023, 'radiance_records': 869, 'splat_s': 0.06591,
         'radiance_splat_s': 0.9355, 'total_s': 12.18}

def chart(result: dict, out: pathlib.Path):
    """The splat render as a point on path's error-against-time curve."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    curve = result['path_curve']
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog([c['seconds'] for c in curve], [c['relmse_net'] for c in curve], 'o-', color='k',
              label='path (max_depth=3), ' + ','.join(str(c['spp']) for c in curve) + ' spp')
    ax.loglog([result['seconds']], [result['relmse_net']], 's', color='C3', markersize=9,
              label=f"splat: order {result['harmonics']['order']}, a = {result['accuracy']}, "
                    f"radiance a = {result.get('radiance_accuracy')}")
    ax.loglog([result['path_equal_error_s']], [result['relmse_net']], 'x', color='k')
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel('seconds (warm)')
    ax.set_ylabel('relMSE less the reference\'s noise')
    ax.set_title(f"cornell_glossy {result['res']}: {result['speedup']:.1f}x at equal error")
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == '__main__':
    if sys.argv[1:2] == ['--chart']:    # redraw from a saved result
        result = json.loads(pathlib.Path(sys.argv[2]).read_text())
        chart(result, pathlib.Path(sys.argv[3]))
        sys.exit(0)
    args = ['--scene', 'cornell_glossy', '--accuracy', '0.25', '--radiance-accuracy', '0.25',
            '--hsh-order', '10', *sys.argv[1:]]
    r = main(args)
    out = ROOT / 'benchmarks' / 'results' / f"cornell_glossy_{r['res']}.png"
    chart(r, out)
    print(f'wrote {out.relative_to(ROOT)}')
    s = r['stage_seconds']
    print('\n                      this run     paper (Quadro FX 3400)')
    print(f'  irradiance records  {r["records"]:8d}     {PAPER["records"]}')
    print(f'  radiance records    {r["radiance_records"]:8d}     {PAPER["radiance_records"]}')
    print(f'  irradiance splat    {s["splat"]:8.3f} s   {PAPER["splat_s"]:.3f} s')
    print(f'  radiance splat      {s["radiance_splat"]:8.3f} s   {PAPER["radiance_splat_s"]:.3f} s')
    print(f'  total               {r["seconds"]:8.2f} s   {PAPER["total_s"]:.2f} s')
