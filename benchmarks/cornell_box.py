"""Benchmark: the Cornell box at 1000 x 1000 against `path` at equal error.

    ./run.sh bench [--res 1000] [--accuracy 0.15] [--spp 4] [--runs 3]

Time per stage, records, rays cast, rays per second, and the time `path`
(max_depth=3) needs to reach the same relMSE against a converged reference,
measured in the same run (see equal_error.py).
"""

import sys

from equal_error import main

if __name__ == '__main__':
    main(['--scene', 'cornell_box', *sys.argv[1:]])
