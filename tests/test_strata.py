"""The stratified points of a pixel (mi_splat.strata) fill the joint space
of every two groups of dimensions, so that a pixel's estimate converges to
its integral, not to one along a line of that space (engineering notes,
"Stratified points")."""

import itertools

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mi_splat import strata
from mi_splat.strata import ALPHAS, PixelStrata

PIXELS, N = 256, 1024


@pytest.mark.parametrize('g1,g2', list(itertools.combinations(sorted(ALPHAS), 2)))
def test_two_groups_fill_their_joint_space_in_every_pixel(g1, g2):
    """The mean over a pixel's N points of [u < 1/2][v < 1/2] (u a
    coordinate of one group, v one of the other) is 1/4 in every pixel,
    whatever its random shift: within 0.03 at N = 1024 (two groups on one
    sequence give anything from 0 to 1/2)."""
    st = PixelStrata(dr.arange(mi.UInt32, PIXELS * N), N, 11)
    a = st.point(0, 1, g1, len(ALPHAS[g1]))
    b = st.point(0, 1, g2, len(ALPHAS[g2]))
    for u, v in itertools.product(a, b):
        f = np.array((u < 0.5) & (v < 0.5)).reshape(PIXELS, N).mean(1)
        assert np.abs(f - 0.25).max() < 0.03, (g1, g2)


def test_each_group_is_stratified():
    """Within a group a pixel's N points fill every one of N/16 cells of the
    first coordinate with 16 +- 4 points (independent points: +- 15)."""
    st = PixelStrata(dr.arange(mi.UInt32, PIXELS * N), N, 3)
    for g in ALPHAS:
        for u in st.point(0, 1, g, len(ALPHAS[g])):
            counts = np.apply_along_axis(np.bincount, 1, (np.array(u).reshape(PIXELS, N)
                                                          * (N // 16)).astype(int),
                                         minlength=N // 16)
            assert np.abs(counts - 16).max() <= 4, g


def test_groups_have_their_own_coordinates():
    st = PixelStrata(dr.arange(mi.UInt32, 16), 4, 0)
    with pytest.raises(ValueError, match='coordinates'):
        st.point(0, 1, strata.EMITTER, 3)
