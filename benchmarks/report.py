"""Today's results: ``docs/results.md`` and the README's results table from
the equal-error benchmarks' JSON results, in one command.

    python benchmarks/report.py            # writes docs/results.md and the README's table
    python benchmarks/report.py FILE.json  # prints one result's tables

The results are those in ``benchmarks/results/`` (the benchmarks write them:
``./run.sh bench``, ``bench-glossy``, ``bench-sun-sky``, ``bench-table1`` and
``benchmarks/equal_error.py --scene sponza``), each with the machine and the
commit it ran on.  For each: the render (time, first render in a new process,
stage times, records, routes), its relMSE with the reference's noise, the
error budget, ``path``'s curve and the equal-error speedups over ``path`` and
over ``path`` + OIDN.  The README's table is the summary table, between its
``<!-- results -->`` markers.
"""

import json
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / 'benchmarks' / 'results'
STAGES = ('gbuffer', 'pick', 'records', 'splat', 'radiance_records', 'radiance_splat',
          'direct', 'traced', 'compose')
PARTS = ('direct', 'records', 'edges', 'interpolation', 'reference')
# (name in the table, result file, key inside a Table 1 file, command)
BENCHMARKS = (
    ('Sponza, sun + sky', 'sponza_sun_sky_512_a0.1.json', None, './run.sh bench-sun-sky'),
    ('Sponza, two point lights', 'sponza_512_a0.1.json', None,
     'python benchmarks/equal_error.py --scene sponza --res 512 --accuracy 0.1'),
    ('Sponza (Table 1)', 'table1_1000.json', 'sponza', './run.sh bench-table1'),
    ('Sibenik (Table 1)', 'table1_1000.json', 'sibenik', './run.sh bench-table1'),
    ('Cornell box', 'cornell_box_1000_a0.15.json', None, './run.sh bench'),
    ('glossy Cornell box', 'cornell_glossy_1000_a0.25_ra0.25.json', None,
     './run.sh bench-glossy'),
    ('Cornell box', 'cornell_box_256_a0.15.json', None,
     'python benchmarks/equal_error.py --scene cornell_box --res 256 --spp 16'),
)


def load(file: str, key=None):
    path = RESULTS / file
    if not path.exists():
        return None
    r = json.loads(path.read_text())
    return r['results'][key] if key else r


def _first(r, who):
    f = (r.get('first_render') or {}).get(who) or {}
    return f"{f['empty']:.2f} / {f['disk']:.2f} s" if f else 'n/a'


def summary(rows) -> str:
    """The summary table: one row per benchmark."""
    lines = ['| scene | size, a, spp | records | render warm (first: empty cache / kernels on '
             'disk) | relMSE (net) | `path` at that error | speedup | over `path` + OIDN | '
             'commit |', '|---|---|---|---|---|---|---|---|---|']
    for name, r, _ in rows:
        records = f"{r['records']:,}" + (f" + {r['radiance_records']:,}"
                                         if r.get('radiance_records') else '')
        oidn = f"{r['speedup_oidn']:.1f}×" if r.get('speedup_oidn') else ''
        lines.append(
            f"| {name} | {r['res']}², {r['accuracy']}, {r['spp']} | {records} | "
            f"{r['seconds']:.2f} s ({_first(r, 'splat')}) | {r['relmse']:.2e} "
            f"({r['relmse_net']:.2e}) | {r['path_equal_error_s']:.0f} s | "
            f"**{r['speedup']:.1f}×** | {oidn} | {r.get('commit', 'not recorded')} |")
    return '\n'.join(lines)


def report(r: dict) -> str:
    """One result's tables."""
    lines = [f"**{r['scene']} {r['res']}²**, a = {r['accuracy']}, {r['spp']} spp "
             f"(machine: {r['machine']}; commit {r.get('commit', 'not recorded')})", '']
    stage = ', '.join(f'{k} {r["stage_seconds"][k]:.3f}' for k in STAGES
                      if r['stage_seconds'].get(k, 0) > 0.0005)
    routes = ', '.join(f"{l['type']} {l['route']}" for l in r['lights'])
    lines += [f"- render: {r['seconds']:.2f} s warm (first render in a new process: "
              f"{_first(r, 'splat')}; `path`'s: {_first(r, 'path')}), stages (s): {stage}",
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
                  f"{r['path_equal_error_s']:.1f} s: **{r['speedup']:.1f}×** at equal error."]
    if r.get('speedup_oidn'):
        lines += [f"`path` + OIDN reaches it in {r['oidn_equal_error_s']:.1f} s: "
                  f"**{r['speedup_oidn']:.1f}×**."]
    return '\n'.join(lines) + '\n'


def write():
    rows = [(name, r, cmd) for name, file, key, cmd in BENCHMARKS
            if (r := load(file, key)) is not None]
    machines = sorted({r['machine'] for _, r, _ in rows})
    text = ['# Results at today\'s defaults', '',
            'Generated by `python benchmarks/report.py` from `benchmarks/results/` '
            '(do not edit). Every render warm, `path` (`max_depth=3`) timed in the same '
            'run to the splat\'s relMSE less the reference\'s own noise; the first render '
            'in a new process beside it. Machine: ' + '; '.join(machines) + '.', '',
            summary(rows), '']
    for name, r, cmd in rows:
        text += [f'## {name}, {r["res"]}²', '', f'`{cmd}`', '', report(r)]
    (ROOT / 'docs' / 'results.md').write_text('\n'.join(text))
    readme = ROOT / 'README.md'
    s = readme.read_text()
    block = f'<!-- results -->\n{summary(rows)}\n<!-- /results -->'
    s, n = re.subn(r'<!-- results -->.*?<!-- /results -->', lambda m: block, s, flags=re.S)
    if n != 1:
        raise SystemExit('README.md has no <!-- results --> block')
    readme.write_text(s)
    print(f'wrote docs/results.md and the README table ({len(rows)} benchmarks)')


if __name__ == '__main__':
    if len(sys.argv) > 1:
        for name in sys.argv[1:]:
            print(report(json.loads(pathlib.Path(name).read_text())))
    else:
        write()
