"""The rod's min-average co-design on six cables (issue 14), where each pose's block is the
min-norm's KKT system through the rod's integration with its pinned set (a module of its own: its
~15 min run beside test_codesign_rod.py's under pytest-xdist)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import judged
from neckopt import codesign


def test_rod_min_average_on_six_cables__judged_by_the_production_rod(hex6):
    """Six cables off the paper's layout, where each pose's block is the min-norm's KKT system
    through the rod's integration with its pinned set: the min-average T_sum co-design under the
    rod meets every limit on the check grid and its value is the production rod's quadrature at
    its design (1e-9), where the production holds cables at tension_min. The linear co-design's
    design (its start) is not feasible under the rod: its spring, compressed 1 mm at t0, loses
    that as the rod bends, and its min-norm tensions fall below zero. (No random neighbours here:
    judged's check grid costs ~1 min a design.)"""
    res = codesign.codesign(hex6, "average", "sum", model="rod")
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
