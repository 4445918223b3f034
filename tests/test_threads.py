"""Thread and process safety: the cached kernels and solvers give, under concurrency, exactly the
results of serial calls (issue 12)."""
import math
import multiprocessing
from pathlib import Path
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import neckopt
from neckopt.api import solve_grid, workspace
from neckopt.config import Payload

PROTOTYPE = str(Path(__file__).resolve().parents[1] / "configs" / "gao2012.yaml")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    # Compiled code goes to a cache of the test session, never the user's (spawned workers inherit it).
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path_factory.getbasetemp() / "neckopt_cache"))


def _grid_inputs(n, seed):
    rng = np.random.default_rng(seed)
    return [(np.sort(rng.uniform(0, 2 * math.pi, 7)), np.sort(rng.uniform(0.01, 0.35, 4)),
             float(rng.uniform(0.0, 0.4))) for _ in range(n)]


def _grid_fields(mech, model, ts, tp, mass):
    g = solve_grid(mech, ts, tp, model=model, mass=mass)
    return g.tensions, g.lengths, g.s0, g.F1, g.M, g.residual, g.spine_residual, g.status


def _assert_same(a, b):
    for x, y in zip(a, b):
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (x, y)


@pytest.mark.parametrize("model", ["linear", "elastica"])
def test_solve_grid__threads_equal_serial__40_calls_4_threads(mech, model):
    inputs = _grid_inputs(40, seed=12)
    serial = [_grid_fields(mech, model, *args) for args in inputs]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda args: _grid_fields(mech, model, *args), inputs))
    for s, t in zip(serial, threaded):
        _assert_same(s, t)


@pytest.mark.parametrize("model,method", [("linear", "ipopt"), ("elastica", "newton"), ("elastica", "ipopt")])
def test_solve_poses__threads_equal_serial__shared_solvers(mech, model, method):
    rng = np.random.default_rng(5)
    n = 12 if method == "ipopt" else 24
    inputs = [(rng.uniform(0, 2 * math.pi, 3), rng.uniform(0.01, 0.3, 3)) for _ in range(n)]

    def run(args):
        s = neckopt.solve_poses(mech, theta_s=args[0], theta_p=args[1], model=model, method=method)
        return s.tensions, s.s0, s.residual, s.status, s.iterations

    serial = [run(a) for a in inputs]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(run, inputs))
    for s, t in zip(serial, threaded):
        _assert_same(s, t)


def test_workspace__threads_equal_serial__payload_set(mech):
    boxed = mech.replace(payload=Payload((0.05, 0.4), (0.0, 0.03)))
    limits = [math.radians(d) for d in (10, 15)]  # each call ~3 s, mostly the certificate

    def run(theta_p_max):
        ws = workspace(boxed, (4, 2), theta_p_max=theta_p_max)
        return ws.low, ws.high, ws.equilibrium, ws.feasible, np.array([
            ws.continuous_min.tension, ws.continuous_max.tension])

    serial = [run(t) for t in limits]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(run, limits))
    for s, t in zip(serial, threaded):
        _assert_same(s, t)


def _grid_in_worker(args):
    model, ts, tp, mass = args
    mech = neckopt.load_config(PROTOTYPE)
    return _grid_fields(mech, model, ts, tp, mass)


def test_solve_grid__process_pool_equals_in_process__spawn(mech):
    inputs = [(model, *args) for model in ("linear", "elastica") for args in _grid_inputs(3, seed=3)]
    serial = [_grid_fields(mech, *args) for args in inputs]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        remote = list(pool.map(_grid_in_worker, inputs))
    for s, r in zip(serial, remote):
        _assert_same(s, r)
