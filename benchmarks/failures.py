"""Where caching fails, as a suite: every case of
:mod:`mi_splat.evaluation.failures` against ``path`` at equal time.

    python benchmarks/failures.py [--res 128] [--spp 8] [--ref-spp 1024]
        [--cases thin_wall,spot] [--out docs/charts/failures]

Per case: the splat's brightness against the reference, relMSE and the
relMSE of 8 x 8 block means (blotches) of the splat and of ``path`` given
the same time, the reference's own noise, the records; a contact sheet
(splat | path | reference | error maps) per case in ``--out``; the
Markdown table of docs/where-caching-fails.md on stdout.
"""

from __future__ import annotations

import argparse
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--res', type=int, default=128)
    p.add_argument('--spp', type=int, default=8)
    p.add_argument('--ref-spp', type=int, default=1024)
    p.add_argument('--cases', default=None)
    p.add_argument('--out', default=str(ROOT / 'docs' / 'charts' / 'failures'))
    args = p.parse_args()

    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat.evaluation import failures
    from mi_splat.progress import progress

    names = args.cases.split(',') if args.cases else list(failures.CASES)
    rows = []
    for name in progress(names, desc='failures'):
        rows.append((failures.CASES[name], failures.run_case(
            failures.CASES[name], args.res, args.spp, args.ref_spp, args.out)))
    print(f'\n{args.res} px, splat {args.spp} spp, path at equal time, reference '
          f'{args.ref_spp} spp\n')
    print('| case | what fails | brightness | relMSE splat / path (spp) | blurred splat / '
          'path | ref. noise | records | splat s |')
    print('|---|---|---|---|---|---|---|---|')
    for case, r in rows:
        if r.status != 'ok':
            print(f'| {case.name} | {case.fails} | {r.status}: {r.reason} | | | | | |')
            continue
        print(f'| [{case.name}](charts/failures/{case.name}.png) | {case.fails} | '
              f'{r.brightness:.3f} | {r.relmse:.2e} / {r.path_relmse:.2e} ({r.path_spp}) | '
              f'{r.blurred:.2e} / {r.path_blurred:.2e} | {r.reference_noise:.1e} | '
              f'{r.records} | {r.seconds:.2f} |')


if __name__ == '__main__':
    main()
