"""Benchmark: the glossy Cornell box (Phong-20 back wall) at 1000 x 1000 with
the paper's settings (Section 6.1: HSH order 10, accuracy 0.25 for both
irradiance and radiance records), against `path` at equal error.

    ./run.sh bench-glossy [--res 1000] [--hsh-order 10|auto] [--runs 3]

Prints the irradiance and radiance record counts and splat times next to the
paper's (3023 and 869 records, 66 ms and 936 ms of splatting, 12.18 s in
all, on a 2005 GPU) and writes benchmarks/results/cornell_glossy_*.json.
"""

import sys

from equal_error import main

PAPER = {'records': 3023, 'radiance_records': 869, 'splat_s': 0.06591,
         'radiance_splat_s': 0.9355, 'total_s': 12.18}

if __name__ == '__main__':
    args = ['--scene', 'cornell_glossy', '--accuracy', '0.25', '--radiance-accuracy', '0.25',
            '--hsh-order', '10', *sys.argv[1:]]
    r = main(args)
    s = r['stage_seconds']
    print('\n                      this run     paper (Quadro FX 3400)')
    print(f'  irradiance records  {r["records"]:8d}     {PAPER["records"]}')
    print(f'  radiance records    {r["radiance_records"]:8d}     {PAPER["radiance_records"]}')
    print(f'  irradiance splat    {s["splat"]:8.3f} s   {PAPER["splat_s"]:.3f} s')
    print(f'  radiance splat      {s["radiance_splat"]:8.3f} s   {PAPER["radiance_splat_s"]:.3f} s')
    print(f'  total               {r["seconds"]:8.2f} s   {PAPER["total_s"]:.2f} s')
