"""The rod's co-designs on six cables (issue 14), where each pose's block is the min-norm's KKT
system through the rod's integration with its pinned set (a module of its own: its ~25 min run
beside test_codesign_rod.py's under pytest-xdist)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import judged, rod_min_max_meets_the_straight_bound
from neckopt import codesign


@pytest.fixture(scope="module")
def average(hex6):
    """The rod's min-average T_sum co-design of hex6 (~13 min from a cold cache)."""
    return codesign.codesign(hex6, "average", "sum", model="rod")


def test_rod_min_average_on_six_cables__judged_by_the_production_rod(hex6, average):
    """Six cables off the paper's layout, where each pose's block is the min-norm's KKT system
    through the rod's integration with its pinned set: the min-average T_sum co-design under the
    rod meets every limit on the check grid and its value is the production rod's quadrature at
    its design (1e-9), where the production holds cables at tension_min. The linear co-design's
    design (its start) is not feasible under the rod: its spring, compressed 1 mm at t0, loses
    that as the rod bends, and its min-norm tensions fall below zero. (No random neighbours here:
    judged's check grid costs ~1 min a design.)"""
    res = average
    assert res.success, res.message
    assert res.model == "rod" and res.objective == "average"
    value, ok = judged(hex6, res.variables, "sum")
    assert ok and value == pytest.approx(res.value, rel=1e-9)
    assert res.limits["binding_limits"] == []
    at = codesign.mechanism_of(hex6, res.variables, True)
    assert codesign.pinned_sets(at, "rod", np.array(codesign.nodes(hex6, "sum")[:2]), 12)[:6].any()
    linear = codesign.codesign(hex6, "average", "sum")
    assert linear.success
    assert linear.variables["free_length"] - hex6.t0 < 1.1e-3 and not judged(hex6, linear.variables, "sum")[1]


def test_rod_min_max_on_six_cables__meets_the_straight_bound(hex6, average):
    """The rod's min-max T_sum on six cables, started (as codesign._base starts it) from the rod's
    min-average: it meets the straight spring's lower bound by hand
    (conftest.rod_min_max_meets_the_straight_bound: the bound min_compression - m g to 1e-9 N in
    its first stage, the production rod's check grid and the continuous search no higher, every
    limit held) -- its first stage's optimum is therefore global (the bound holds for every
    design)."""
    res = codesign.codesign(hex6, "minmax", "sum", model="rod", start_from=average)
    rod_min_max_meets_the_straight_bound(hex6, res, "sum")
    assert res.start == average.variables
    assert (0.0, 0.0) in res.active_poses
    assert judged(hex6, res.variables, "sum")[1]
