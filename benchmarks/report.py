"""Markdown tables from the equal-error benchmarks' results (one run each).

    python benchmarks/report.py results/sponza_sun_sky_512_a0.1.json [...]

For each result: the render (time, stage times, records, routes), its relMSE
with the reference's noise, the error budget, `path`'s curve and the
equal-error speedup.  The tables in docs/measurements.md are this script's
output, pasted.
"""

import json
import pathlib
import sys

STAGES = ('gbuffer', 'pick', 'records', 'splat', 'radiance_records', 'radiance_splat',
          'direct', 'traced', 'compose')
PARTS = ('direct', 'records', 'edges', 'interpolation', 'reference')


def report(r: dict) -> str:
    lines = [f"**{r['scene']} {r['res']}²**, a = {r['accuracy']}, {r['spp']} spp "
             f"(machine: {r['machine']})", '']
    stage = ', '.join(f'{k} {r["stage_seconds"][k]:.3f}' for k in STAGES
                      if r['stage_seconds'].get(k, 0) > 0.0005)
    routes = ', '.join(f"{l['type']} {l['route']}" for l in r['lights'])
    lines += [f"- render: {r['seconds']:.2f} s warm (median of the runs; first render "
              f"{r['first_render_s']:.2f} s), stages (s): {stage}",
              f"- records {r['records']}" + (f", radiance records {r['radiance_records']}"
                                              if r['radiance_records'] else '') +
              f", passes {r['passes']}, rays {r['rays'] / 1e6:.1f} M; lights: {routes}",
              f"- relMSE {r['relmse']:.2e}; the reference's own noise "
              f"{r['reference_noise']:.2e}; net {r['relmse_net']:.2e}"]
    b = r.get('budget')
    if b:
        lines += ['', '| part | relMSE | share |', '|---|---|---|']
        lines += [f"| {p} | {b['parts'][p]:.2e} | {b['parts'][p] / b['total']:.0%} |"
                  for p in PARTS]
        lines += [f"| total (the budget's render) | {b['total']:.2e} | |"]
    lines += ['', '| `path` spp | seconds | relMSE | net |', '|---|---|---|---|']
    lines += [f"| {c['spp']} | {c['seconds']:.2f} | {c['relmse']:.2e} | {c['relmse_net']:.2e} |"
              for c in r['path_curve']]
    lines += ['', f"`path` reaches the net relMSE {r['relmse_net']:.2e} in "
                  f"{r['path_equal_error_s']:.1f} s: **{r['speedup']:.1f}×** at equal error.", '']
    return '\n'.join(lines)


if __name__ == '__main__':
    for name in sys.argv[1:]:
        print(report(json.loads(pathlib.Path(name).read_text())))
