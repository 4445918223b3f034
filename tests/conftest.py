import math
import os
from pathlib import Path

import pytest

from neckopt import load_config

ROOT = Path(__file__).resolve().parents[1]
PROTOTYPE = ROOT / "configs" / "gao2012.yaml"


def near_critical(mech, excess):
    """mech with its rigidity `excess` (relative) above the one that buckles it at t0."""
    import dataclasses
    from neckopt import spring
    critical = spring.buckling_parameter(mech.spring, mech.t0) ** 2 * mech.spring.beta0 / (4 * math.pi ** 2)
    return mech.replace(spring=dataclasses.replace(mech.spring, flexural_rigidity=critical * (1 + excess)))


def onto_preload(mech, v: dict) -> dict:
    """A co-design's values v with the free length raised, where needed, to the least preload
    F2 = K (l0 - t0) >= min_compression (K does not depend on l0): random neighbours of an optimum
    on that bound then keep it (1 % of l0 is 8 % of l0 - t0: most would fail it otherwise)."""
    from neckopt.codesign import formula_rate
    K = formula_rate(mech.spring.shear_modulus, v["wire_diameter"], v["coil_radius"], v["active_coils"])
    return {**v, "free_length": max(v["free_length"], v["t0"] + mech.min_compression * (1 + 1e-9) / K)}


def neighbours(mech, space, values: dict, rng, n: int):
    """n random neighbours of a co-design optimum within the bounds: each free variable moved by
    1 % (normal), the wire only thicker where the stress limit binds (a thinner one breaks it),
    the free length raised onto the least preload (onto_preload)."""
    from neckopt.codesign import mechanism_of
    import numpy as np
    from neckopt.statics import solve_poses
    at = mechanism_of(mech, values, True)
    stress = solve_poses(at, [0.0, 0.3], [mech.theta_p_max] * 2).margins.shear_stress
    thicker = mech.spring.max_shear_stress is not None and np.nanmin(stress) < 1e-3 * mech.spring.max_shear_stress
    for _ in range(n):
        v = dict(values)
        for name, lo, hi in zip(space.free, space.lower, space.upper):
            step = rng.normal(scale=0.01)
            v[name] = float(np.clip(v[name] * (1 + (abs(step) if name == "wire_diameter" and thicker else step)), lo, hi))
        yield onto_preload(mech, v)


def slot_jacobians_match_differences(slot_functions, x0, w0, q, qc, pinned=None) -> None:
    """Every co-design slot Function's rows (codesign._slot_functions: node, block, slot, spine,
    pairs) differentiated in the design x and the pose block w, against central differences at
    (x0, w0) (any point will do: the block need not solve its pose), `pinned` the blocks' pinned
    sets (none pinned by default)."""
    import casadi as ca
    import numpy as np
    node, block, slot, spine, _, pairs, _ = slot_functions
    y0 = np.r_[x0, w0]
    pin = np.zeros(block.size1_in(3)) if pinned is None else pinned
    for f, args in ((node, (q, 25.0)), (block, (q,)), (slot, (q, 25.0)), (spine, (q,)), (pairs, (qc,))):
        def call(y):
            return ca.vertcat(*f.call([y[:len(x0)], *map(ca.DM, args), y[len(x0):], *([] if f is node else [pin])]))
        Y = ca.MX.sym("y", len(y0))
        J = np.array(ca.Function("J", [Y], [ca.jacobian(call(Y), Y)])(y0))
        h = 1e-6
        fd = np.column_stack([(np.array(call(ca.DM(y0 + h * e))).ravel() - np.array(call(ca.DM(y0 - h * e))).ravel())
                              / (2 * h) for e in np.eye(len(y0))])
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(J).max()))


def design_x(mech, scale: float = 1.0, kept=("active_coils",)):
    """(space, x): a config's co-design space and its own design as the NLP's scaled variables,
    every free variable but those `kept` multiplied by `scale` (another design to test at)."""
    import numpy as np
    from neckopt import codesign
    sp_ = codesign.space(mech)
    start = codesign.start_values(mech)
    return sp_, np.array([start[n] * (1.0 if n in kept else scale) / codesign.SCALE[n] for n in sp_.free])


def spine_rows_3d(rows, n: int, S: int, sp, lim, M_ref: float):
    """What a 3D spine's limit rows (codesign_pose._spine_rows_3d) imply at one pose of n cables
    and S points: the clearance margin (m), the largest wire shear stress (Pa), and the coil gap's
    rows (its bound B / M_ref, then (B^2 - |m_b|^2) / M_ref^2 per point)."""
    import math
    import numpy as np
    from neckopt import codesign_pose, limits
    need = sp.coil_radius + sp.wire_diameter / 2 + lim.clearance + codesign_pose.CLEARANCE_ALLOWANCE
    clearance = need * np.sqrt(rows[:n * S].min() + 1) - need + codesign_pose.CLEARANCE_ALLOWANCE
    bound, square = (rows[n * S + i * S:n * S + (i + 1) * S] for i in range(2))
    wahl = limits.wahl_factor(2 * sp.coil_radius / sp.wire_diameter)
    tau = ((1 - codesign_pose.STRESS_ALLOWANCE) * sp.max_shear_stress
           - 16 * wahl * (bound * M_ref - bending_from_rows(bound, square, M_ref)) / (math.pi * sp.wire_diameter ** 3))
    return clearance, tau.max(), rows[(n + 2) * S:]


def bending_from_rows(bound, square, M_ref: float):
    """|m_b| at each point from a limit's pair of rows B / M_ref and (B^2 - |m_b|^2) / M_ref^2."""
    import numpy as np
    return np.sqrt(np.maximum((bound * M_ref) ** 2 - square * M_ref ** 2, 0))


def layout_angles(layout: str) -> list:
    """The cable angles (deg) of configs/<layout>.yaml."""
    import yaml
    return yaml.safe_load((ROOT / "configs" / f"{layout}.yaml").read_text())["geometry"]["cable_angles_deg"]


def codesign_config(tmp_path_factory, name: str, geometry: dict, **limits_):
    """configs/gao2012_codesign.yaml (spring, limits, bounds) with `geometry`'s keys and the limits
    `limits_` changed, named `name`, loaded from a file of its own."""
    import yaml
    cfg = yaml.safe_load((ROOT / "configs" / "gao2012_codesign.yaml").read_text())
    cfg["geometry"].update(geometry)
    cfg["name"] = name
    cfg["limits"].update(limits_)
    path = tmp_path_factory.mktemp(name) / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return load_config(path)


@pytest.fixture(scope="session")
def paper_elastica_optimum():
    """The prototype's min-max T_max co-design under the elastica (configs/gao2012_codesign.yaml),
    computed once for the modules that judge it (tests/test_codesign.py, test_codesign_planar.py)."""
    from neckopt import codesign
    res = codesign.codesign(load_config(ROOT / "configs" / "gao2012_codesign.yaml"), "minmax", "max",
                            model="elastica")
    assert res.success, res.message
    return res


def run(capsys, *argv):
    """main(argv) as the command line runs it: (exit code, stdout, stderr)."""
    from neckopt.cli import main
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Compiled code goes to a cache of this test run's own, not the user's: one for all of
    pytest-xdist's workers (the cache is safe for concurrent processes), so each library is
    compiled once per run."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_CACHE", str(root / "neckopt_cache"))
        yield


@pytest.fixture(scope="session")
def mech():
    return load_config(PROTOTYPE)


@pytest.fixture
def write_config(tmp_path):
    """Write a variant of the prototype YAML with some text replaced; returns its path."""
    def write(old: str | None = None, new: str = "", name: str = "variant.yaml", append: str = ""):
        text = PROTOTYPE.read_text()
        if old is not None:
            assert old in text, old
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text + append)
        return path
    return write


DEG = math.pi / 180


@pytest.fixture(scope="session")
def hex6():
    """configs/hex60_codesign.yaml -- six cables off the paper's layout, where the rod's blocks are
    the min-norm's KKT system through its integration -- with the rod in 10 steps (its 40 would
    make the co-design ~4x slower); the NLP's blocks and the production rod that judges them
    integrate alike."""
    return load_config(ROOT / "configs" / "hex60_codesign.yaml").replace(rod_nodes=10)


def judged(mech, values, measure="max", model="rod"):
    """An independent evaluation by the production solve of the spine `model`: the check grid
    solved (the general one; design.py's on the paper's layout), the limits by limits.margins, the
    pose-free limits by hand, the average by the production (statics.solve_poses: under min-norm
    its tensions bounded where they would leave their limits) at the quadrature's nodes
    (codesign.nodes: the general one; the paper's 16 x 16 Gauss-Legendre). Returns (value,
    feasible); the value is NaN where a node is unsolved."""
    import math
    from neckopt import codesign, statics
    from neckopt.design import _check_grid, general_check_grid, measure_of
    at = codesign.mechanism_of(mech, values, True)
    sp = at.spring
    s = statics.solve_poses(at, *(_check_grid(at) if at.is_paper_layout else general_check_grid(at)), model=model)
    F2 = sp.rate * (sp.free_length - at.t0)
    index = 2 * sp.coil_radius / sp.wire_diameter
    ok = (s.success.all() and s.feasible.all() and F2 >= mech.min_compression * (1 - 1e-9)
          and 4 * math.pi ** 2 * sp.beta0 / (sp.free_length * at.t0) >= mech.limits.buckling_margin * F2
          and mech.spring_index_bounds[0] <= index <= mech.spring_index_bounds[1])
    qs, qp, weights = codesign.nodes(at, measure)
    T = statics.solve_poses(at, qs, qp, model=model).tensions
    return float(measure_of(T, measure) @ weights), bool(ok)


def rod_min_max_meets_the_straight_bound(mech, res, measure):
    """The rod's min-max co-design `res` against its lower bound by hand: bending relieves the
    spring's compression under the rod (its ends held t0 apart, its arc longer), so the worst pose
    is near the straight spring, where the cables' axial components carry F2 - m g, and T_sum >=
    F2 - m g >= min_compression - m g, T_max >= that / N, for every design the co-design may
    choose. Its first stage (LEXICOGRAPHIC; its message states the value) meets the bound to
    1e-9 N (to IPOPT's acceptable tolerance, 1e-6, where its last solve stopped there: the
    message says so), its second takes the least wire volume with the measure within TIE_BREAK
    of it at the held poses: the value lies within TIE_BREAK of the bound, the straight pose's
    production measure (its F2 = K (l0 - t0)) between the bound and the value, no check pose and no local
    search finds more than the value (1e-7), and every limit holds."""
    import re
    import numpy as np
    from neckopt import codesign, statics
    from neckopt.design import _check_grid, general_check_grid, measure_of
    assert res.success, res.message
    assert res.model == "rod" and res.objective == "minmax"
    m, _ = mech.payload.nominal
    bound = (mech.min_compression - m * mech.gravity) / (mech.n_cables if measure == "max" else 1)
    stages = re.search(rf"\(rounds 1-\d+(, IPOPT acceptable)?: ([0-9.]+) N\); then rounds? [0-9-]+: the least "
                       rf"wire volume with T_{measure} within", res.message)
    assert stages, res.message
    first = float(stages.group(2))                          # printed to 1e-9 N
    assert bound - 1e-9 <= first <= bound + (1e-9 if stages.group(1) is None else 1e-6)
    assert bound - 1e-9 <= res.value <= first + codesign.TIE_BREAK + 1e-9
    at = codesign.mechanism_of(mech, res.variables, True)
    straight = statics.solve_poses(at, [0.0, 0.5], [0.0, 0.0], model="rod")
    assert straight.success.all()
    np.testing.assert_allclose(straight.F2, at.spring.rate * (at.spring.free_length - at.t0), rtol=1e-9)
    assert bound - 1e-9 <= measure_of(straight.tensions, measure).max() <= res.value + 1e-9
    s = statics.solve_poses(at, *(_check_grid(at) if mech.is_paper_layout else general_check_grid(at)), model="rod")
    assert s.success.all() and s.feasible.all()
    assert np.nanmax(measure_of(s.tensions, measure)) <= res.value * (1 + 1e-7)
    assert res.continuous_value <= res.value * (1 + 1e-7)
    assert res.limits["binding_limits"] == []
