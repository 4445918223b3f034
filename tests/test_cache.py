"""The on-disk cache of compiled code (issue 13 item 1), the in-process caches, and the fallback to
CasADi's VM without a compiler (issue 12)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import casadi as ca
from neckopt import cache, kernels
from neckopt.api import solve_grid
from neckopt.problem import nlp_solver, solver_status

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "gao2012.yaml"

#: A child process: compiled grids (pose kernel, both in-plane solves) and one compiled NLP; prints
#: its compiler runs and results as JSON (floats' repr round-trips exactly).
JOB = f"""
import json, numpy as np, casadi as ca, neckopt
from neckopt import cache, kernels
from neckopt.api import solve_grid
from neckopt.problem import nlp_solver
mech = neckopt.load_config({str(CONFIG)!r})
out = {{}}
for model in ("linear", "elastica"):
    g = solve_grid(mech, np.linspace(0, 6, 5), np.radians([5.0, 12.0, 19.0]), model=model)
    out[model] = g.tensions.ravel().tolist()
x = ca.MX.sym("x", 2)
s = nlp_solver("toy", {{"x": x, "f": (x[0] - 1) ** 4 + ca.sin(x[1]) ** 2 + x[0] * x[1]}}, "sqp")
out["nlp"] = np.array(s(x0=[0.3, 0.2], lbx=-2, ubx=2)["x"]).ravel().tolist()
out["compiles"] = cache.compiles()
print(json.dumps(out))
"""


def _run(env_cache, cwd=None, **env):
    full = {**os.environ, "NECKOPT_CACHE": str(env_cache), **env}
    p = subprocess.run([sys.executable, "-c", JOB], env=full, cwd=cwd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    return json.loads(p.stdout), p.stderr


def _results(out):
    return {k: v for k, v in out.items() if k != "compiles"}


needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@needs_gcc
def test_cache__second_process_compiles_nothing__warm_cache(tmp_path, monkeypatch):
    first, _ = _run(tmp_path / "c")
    second, _ = _run(tmp_path / "c")
    assert first["compiles"] == 3          # pose loops (with the linear in-plane solve), the elastica's, the NLP
    assert second["compiles"] == 0
    assert _results(second) == _results(first)
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path / "c"))
    assert cache.info()["kinds"] == {"inplane_elastica": 1, "nlp": 1, "pose": 1}


@needs_gcc
def test_cache__corrupt_library__rebuilt_not_loaded(tmp_path):
    first, _ = _run(tmp_path / "c")
    libs = sorted((tmp_path / "c").glob("*.so"))
    assert len(libs) == 3
    for lib in libs:                        # truncated: the checksum no longer matches
        data = lib.read_bytes()
        lib.write_bytes(data[:len(data) // 2])
    second, _ = _run(tmp_path / "c")
    assert second["compiles"] == 3
    assert _results(second) == _results(first)
    third, _ = _run(tmp_path / "c")
    assert third["compiles"] == 0


@needs_gcc
def test_cache__two_processes_fill_empty_cache__both_succeed_one_entry_each(tmp_path):
    env = {**os.environ, "NECKOPT_CACHE": str(tmp_path / "c")}
    procs = [subprocess.Popen([sys.executable, "-c", JOB], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    a, b = (json.loads(o[0]) for o in outs)
    assert _results(a) == _results(b)
    libs = sorted((tmp_path / "c").glob("*.so"))
    assert len(libs) == 3
    assert all(cache._intact(lib) for lib in libs)
    assert not [p for p in (tmp_path / "c").iterdir() if p.name.startswith((".build-", ".tmp-"))]
    again, _ = _run(tmp_path / "c")
    assert again["compiles"] == 0


@needs_gcc
def test_clear_caches__in_process_reload_from_disk__no_c_generated__identical(tmp_path, monkeypatch, mech):
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path / "c"))
    cache.clear_caches()
    try:
        before = cache.compiles()
        ts, tp = np.linspace(0, 6, 5), np.radians([4.0, 11.0])
        first = {m: solve_grid(mech, ts, tp, model=m).tensions for m in ("linear", "elastica")}
        assert cache.compiles() - before == 2          # the pose loops (with the linear in-plane solve), the elastica's
        cache.clear_caches()

        def no_codegen(*args, **kwargs):
            raise AssertionError("C generated with a warm cache")
        # Keyed by the serialised Functions: a warm cache loads the kernels without generating C.
        monkeypatch.setattr(ca, "CodeGenerator", no_codegen)
        second = {m: solve_grid(mech, ts, tp, model=m).tensions for m in ("linear", "elastica")}
        assert cache.compiles() - before == 2
        assert all(np.array_equal(first[m], second[m]) for m in first)
    finally:
        cache.clear_caches()     # nothing of this test's cache folder outlives it


@needs_gcc
def test_kernel_key__function_and_loop_parameters__one_entry_each(tmp_path, monkeypatch):
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f1 = ca.Function("toy", [x], [ca.vertcat(x[0] * x[1], x[0] + 2)])
    f2 = ca.Function("toy", [x], [ca.vertcat(x[0] * x[1], x[0] + 3)])     # same shape, one constant off
    rows = np.array([[1.0, 2.0], [3.0, 4.0]])
    before = cache.compiles()
    out = [kernels.MapLoop("toy", f, parallel_min)(rows) for f, parallel_min in ((f1, 4), (f1, 8), (f2, 4), (f1, 4))]
    assert cache.compiles() - before == 3                  # the last one is the first's entry
    assert cache.info()["kinds"] == {"toy": 3}
    for got, want in zip(out, ([[2, 3], [12, 5]], [[2, 3], [12, 5]], [[2, 4], [12, 6]], [[2, 3], [12, 5]])):
        np.testing.assert_array_equal(got, want)


def test_clear_caches__empties_every_lru_cache_of_the_package(mech):
    import neckopt.design
    import neckopt.workspace  # noqa: F401  (their caches too)
    solve_grid(mech, [0.1], [0.2], model="elastica")
    caches = [obj for name, mod in sys.modules.items() if name.startswith("neckopt")
              for obj in vars(mod).values() if callable(getattr(obj, "cache_info", None))]
    assert {c.__name__ for c in caches} >= {"_build_model", "build_elastica", "_pose_loops", "_inplane_kernel",
                                            "square_problem", "_average_nlp", "_payload_problem"}
    assert any(c.cache_info().currsize for c in caches)
    cache.clear_caches()
    assert [c.__name__ for c in caches if c.cache_info().currsize] == []


def test_cache_info_and_clear__counts_kinds__leaves_foreign_files(tmp_path, monkeypatch):
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    key = "0123456789abcdef0123456789abcdef"
    for kind in ("pose", "nlp", "nlp2"):
        for suffix in (".so", ".c", ".sha256"):
            (tmp_path / f"{kind}-{key}{suffix}").write_bytes(b"x" * 10)
    (tmp_path / "notes.txt").write_text("mine")
    info = cache.info()
    assert info == {"path": str(tmp_path), "entries": 2, "bytes": 60, "kinds": {"nlp": 1, "pose": 1}}
    assert cache.clear() == 2
    assert cache.info()["entries"] == 0
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / f"nlp2-{key}.so").exists()        # not a name of ours: kept


def test_cache_directory__env_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path / "a"))
    assert cache.directory() == tmp_path / "a"
    monkeypatch.delenv("NECKOPT_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache.directory() == tmp_path / "x" / "neckopt"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert cache.directory() == tmp_path / "h" / ".cache" / "neckopt"


def _no_gcc_path():
    """A PATH with this Python but without gcc (None if gcc sits beside Python)."""
    bindir = os.path.dirname(sys.executable)
    return None if shutil.which("gcc", path=bindir) else bindir


def test_no_compiler__design_falls_back_to_vm__one_warning_same_numbers(tmp_path):
    path = _no_gcc_path()
    if path is None:
        pytest.skip("gcc is installed beside Python")
    argv = ["design", str(CONFIG), "--objective", "average", "--measure", "sum", "--json"]
    code = f"import sys; from neckopt.cli import main; sys.exit(main({argv!r}))"
    runs = {}
    for label, env in (("no_gcc", {"PATH": path}), ("vm", {"NECKOPT_JIT": "0"})):
        work = tmp_path / label
        work.mkdir()
        p = subprocess.run([sys.executable, "-c", code], cwd=work, capture_output=True, text=True, timeout=300,
                           env={**os.environ, "NECKOPT_CACHE": str(tmp_path / f"cache_{label}"), **env})
        assert p.returncode == 0, p.stderr
        assert "Traceback" not in p.stderr
        assert list(work.iterdir()) == []                   # nothing written to the working directory
        runs[label] = (json.loads(p.stdout), p.stderr)
    assert runs["no_gcc"][1].count("cannot compile") == 1
    assert "gcc is not on PATH" in runs["no_gcc"][1]
    assert runs["vm"][1] == ""                               # NECKOPT_JIT=0 is a choice: no warning
    assert not (tmp_path / "cache_vm").exists()              # and nothing is cached
    keys = ("a", "b", "value", "status")
    assert [runs["no_gcc"][0][k] for k in keys] == [runs["vm"][0][k] for k in keys]


@needs_gcc
def test_compiled_code__nothing_written_to_cwd__cache_elsewhere(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    _run(tmp_path / "c", cwd=work)
    assert list(work.iterdir()) == []
    assert len(list((tmp_path / "c").glob("*.so"))) == 3


@needs_gcc
def test_nlp_solver__compiled_equals_vm__same_status(tmp_path, monkeypatch):
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    x = ca.MX.sym("x", 2)
    nlp = {"x": x, "f": (x[0] - 1) ** 2 + 10 * (x[1] - x[0] ** 2) ** 2, "g": x[0] + x[1]}
    compiled, vm = nlp_solver("rosen", nlp, "ipopt"), nlp_solver("rosen", nlp, "ipopt", jit=False)
    sols = [s(x0=[-1.0, 2.0], lbg=-1, ubg=1.5) for s in (compiled, vm)]
    assert np.allclose(np.array(sols[0]["x"]), np.array(sols[1]["x"]), rtol=0, atol=1e-12)
    assert solver_status(compiled) == solver_status(vm) == "solved"
    assert len(list(tmp_path.glob("nlp-*.so"))) == 1


@pytest.mark.parametrize("jit", [True, False])
def test_sqp_solver__built_and_called__prints_nothing_on_fds(tmp_path, monkeypatch, capfd, jit):
    # Without fd redirection nothing may print: the QP solver's banner would go straight to fd 1.
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    x = ca.MX.sym("x", 3)
    s = nlp_solver("quiet_sqp", {"x": x, "f": ca.sumsqr(x - 0.5) + x[0] * x[2]}, "sqp", jit=jit)
    s(x0=[0, 0, 0], lbx=-1, ubx=1)
    assert solver_status(s) == "solved"
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("jit", ["1", "0"])
def test_kernels__built_and_called__print_nothing_on_fds(tmp_path, monkeypatch, capfd, mech, jit):
    # The VM's maps are serial: CasADi's "not compiled with OpenMP" notice never appears.
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    monkeypatch.setenv("NECKOPT_JIT", jit)
    cache.clear_caches()
    try:
        g = solve_grid(mech, np.linspace(0, 3, 4), np.radians([3.0, 9.0]), model="elastica")
        assert (g.status == "solved").all()
        assert capfd.readouterr() == ("", "")
    finally:
        cache.clear_caches()
