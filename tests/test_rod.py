"""The rod spine (SPEC 5, neckopt/rod.py): its discretisation against the independent shooting
reference, the straight spring, the small-bend approach to the linear model, and SPEC 5's
statements about the paper's layout, measured."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import neckopt
import reference_general as ref
from conftest import DEG, ROOT

GAO, TRI = ROOT / "configs" / "gao2012.yaml", ROOT / "configs" / "tri120.yaml"


@pytest.fixture(autouse=True, scope="module")
def _casadi_vm():
    """The CasADi VM: each rod_nodes value builds new rod kernels, which take tens of seconds to
    compile and a fraction of a second to run in the VM for these few poses."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_JIT", "0")
        yield


@pytest.fixture(scope="module")
def paper():
    return neckopt.load_config(GAO)


@pytest.fixture(scope="module")
def tri():
    return neckopt.load_config(TRI)


def relative_errors(sol, expected):
    pairs = [("s0", "s0"), ("s_perp", "sperp"), ("twist", "psi"), ("F1", "F1"), ("F2", "F2"), ("M", "M")]
    errs = [abs(getattr(sol, a) - expected[b]) / abs(expected[b]) for a, b in pairs]
    return np.r_[errs, np.abs(np.asarray(sol.tensions) - expected["T"]) / np.abs(expected["T"])]


def test_rod_nodes__fourth_order_convergence__against_shooting_reference(tri):
    layout, spring, payload, _ = ref.load_mechanism(TRI)
    expected = ref.solve_rod(layout, spring, {"theta_s": 37 * DEG, "theta_p": 45 * DEG, "t0": 0.085}, payload)
    nodes = (5, 10, 20, 40, 80)
    errors = []
    for n in nodes:
        sol = neckopt.solve(tri.replace(rod_nodes=n), 37 * DEG, 45 * DEG, model="rod")
        assert sol.status == "solved" and sol.residual <= 1e-9
        errors.append(relative_errors(sol, expected).max())
    order = np.log2(np.array(errors[:-1]) / errors[1:])
    # Classical Runge-Kutta: halving the step divides the error by ~16.
    assert np.all((order > 3.8) & (order < 4.2)), (errors, order)
    assert errors[nodes.index(40)] < 1e-6          # the default, well inside the 1e-5 budget


@pytest.mark.parametrize("t0", [0.08, 0.085, 0.09])
@pytest.mark.parametrize("config", [GAO, TRI])
def test_straight_spring__gives_paper_constants__theta_p_zero(config, t0):
    mech = neckopt.load_config(config)
    sol = neckopt.solve(mech, 20 * DEG, 0.0, t0, model="rod")
    K, l0 = mech.spring.rate, mech.spring.free_length
    assert sol.status == "solved"
    assert sol.F2 == pytest.approx(K * (l0 - t0), rel=1e-12)
    # lambda = 1 + F_tip . (Q e_z) / (K l0) with F_tip = -F2 e_z along the straight axis.
    assert 1 - sol.F2 / (K * l0) == pytest.approx(t0 / l0, rel=1e-12)


def test_straight_spring__compressed_rigidity__small_bend_moment_ratio(paper):
    """At a small bend the rod's moment is the linear model's with beta = beta0 t0 / l0, and not
    the one with the uncompressed beta0 (a 21 % larger rigidity)."""
    rod = neckopt.solve(paper, 20 * DEG, 0.5 * DEG, model="rod")
    compressed = neckopt.solve(paper, 20 * DEG, 0.5 * DEG, model="linear")
    stiff = paper.replace(spring=dataclasses.replace(
        paper.spring, flexural_rigidity=paper.spring.beta0 * paper.spring.free_length / 0.085))
    uncompressed = neckopt.solve(stiff, 20 * DEG, 0.5 * DEG, model="linear")
    assert abs(rod.M / compressed.M - 1) < 1e-4
    assert abs(rod.M / uncompressed.M - 1) > 0.1


@pytest.mark.parametrize("config", [GAO, TRI])
def test_small_bends__second_order_approach_to_linear__halved_angle(config):
    mech = neckopt.load_config(config)
    gaps = []
    for tp in (4, 2, 1):
        rod = neckopt.solve(mech, 20 * DEG, tp * DEG, model="rod")
        lin = neckopt.solve(mech, 20 * DEG, tp * DEG, model="linear")
        gaps.append([abs(getattr(rod, k) / getattr(lin, k) - 1) for k in ("s0", "F1", "M", "F2")]
                    + list(np.abs(np.asarray(rod.tensions) / lin.tensions - 1)))
    gaps = np.array(gaps)
    ratio = gaps[:-1] / gaps[1:]
    assert np.all((ratio > 3.8) & (ratio < 4.2)), ratio
    assert gaps.max() < 2e-2


# --- SPEC 5's statements on the paper's layout at theta_s = 20 deg, t0 = 0.085 m (planar) ---------

def test_spec_statement__compression_and_tensions__20_deg_bend(paper):
    rod = neckopt.solve(paper, 20 * DEG, 20 * DEG, model="rod")
    lin = neckopt.solve(paper, 20 * DEG, 20 * DEG, model="linear")
    assert round(rod.F2, 1) == 60.8 and round(lin.F2, 1) == 68.9
    below = 100 * (1 - np.asarray(rod.tensions) / lin.tensions)     # "10-20 % below": integer digits
    assert np.all((np.round(below) >= 10) & (np.round(below) <= 20)), below


def test_spec_statement__cable_2_slack__near_33_deg(paper):
    bend = brentq(lambda tp: neckopt.solve(paper, 20 * DEG, tp * DEG, model="rod").tensions[1], 25, 40, xtol=1e-6)
    assert round(bend) == 33, bend
    past = neckopt.solve(paper, 20 * DEG, (bend + 2) * DEG, model="rod")
    assert past.status == "solved" and not past.feasible and past.tensions[1] < 0


def test_spec_statement__spring_in_tension__past_58_deg(paper):
    bend = brentq(lambda tp: neckopt.solve(paper, 20 * DEG, tp * DEG, model="rod").F2, 45, 70, xtol=1e-6)
    assert round(bend) == 58, bend
    past = neckopt.solve(paper, 20 * DEG, (bend + 2) * DEG, model="rod")
    assert past.status == "solved" and past.F2 < 0
