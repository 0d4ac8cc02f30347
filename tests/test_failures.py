"""The cases caching is known to fail on (mi_splat.evaluation.failures), at
a small size: each renders without NaN, within a few percent of path's
brightness, and with an error blurred over 8 x 8 pixels (blotches) at most
twice path's at the same spp (the full table at 128 px, equal time:
docs/where-caching-fails.md)."""

import numpy as np
import pytest

from mi_splat.evaluation import failures

# (the cases whose remaining defects docs/where-caching-fails.md measures
# get the looser bounds)
LOOSE = {'mirror_chain': 0.06, 'thin_lens': 0.05, 'thin_wall': 0.05}


@pytest.mark.parametrize('name', list(failures.CASES))
def test_failure_case(name, tmp_path):
    row = failures.run_case(failures.CASES[name], res=32, spp=4, ref_spp=256,
                            cache_dir=tmp_path, denoised=False)
    assert row.status == 'ok', row.reason
    assert abs(row.brightness - 1) < LOOSE.get(name, 0.03)
    assert np.isfinite(row.relmse)
    assert row.blurred < 2 * row.same_spp_blurred + row.reference_noise
