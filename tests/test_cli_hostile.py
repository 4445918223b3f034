"""The command line against hostile input (issue 12): exit codes, overrides, CSV, interrupts."""
import filecmp
import io
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from neckopt import api, cli
from neckopt.cli import main
from neckopt.design import DesignResult

from conftest import PROTOTYPE, ROOT, run

CFG = str(PROTOTYPE)



def one_line(err):
    return err.count("\n") == 1 and "Traceback" not in err


# --- exit codes and `success` ---------------------------------------------------------------------

def test_solve_no_equilibrium__exits_1__names_pose_and_reason_record_printed(capsys):
    code, out, err = run(capsys, "solve", CFG, "--theta-s", "20", "--theta-p", "20", "--mass", "50", "--json")
    d = json.loads(out)
    assert code == 1 and d["status"] == "no_equilibrium" and d["success"] is False
    assert one_line(err) and "theta_s=20 deg, theta_p=20 deg" in err and "no_equilibrium" in err


def test_solve_success__json_has_success_beside_status(capsys):
    code, out, err = run(capsys, "solve", CFG, "--theta-s", "20", "--theta-p", "20", "--json")
    d = json.loads(out)
    keys = list(d)
    assert code == 0 and err == "" and d["success"] is True and keys.index("success") == keys.index("status") + 1


def test_solve_batch_one_failure__exits_1__count_and_first_line(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg\n0,10\n\n90,70\n45,75\n")
    code, out, err = run(capsys, "solve", CFG, "--poses", poses, "--model", "elastica", "--json")
    records = json.loads(out)
    assert code == 1 and [r["success"] for r in records] == [True, False, False]
    assert one_line(err) and "2 of 3 pose(s)" in err and f"line 4 of {poses}" in err and "failed" in err


def test_workspace_json__success_and_status(capsys):
    code, out, _ = run(capsys, "workspace", CFG, "--grid", "6x2", "--quiet", "--json")
    d = json.loads(out)
    assert code == 0 and d["status"] == "solved" and d["success"] is True and d["failed_poses"] == 0


@pytest.mark.parametrize("status,success", [("solved", True), ("acceptable", True), ("failed", False),
                                            ("Maximum_Iterations_Exceeded", False)])
def test_design_record__success_from_status(status, success):
    res = DesignResult("average", "sum", "linear", 0.05, 0.06, 1.0, (0.05, 0.06), 1.0, status, 3, 0.1)
    d = api.design_record(res)
    assert d["success"] is success and list(d).index("success") == list(d).index("status") + 1


# --- overrides ------------------------------------------------------------------------------------

def test_mass_negative__exits_2(capsys):
    code, _, err = run(capsys, "solve", CFG, "--theta-s", "0", "--theta-p", "10", "--mass", "-1")
    assert code == 2 and one_line(err) and "--mass" in err and "mass >= 0" in err


@pytest.mark.parametrize("flag", ["--theta-s", "--theta-p", "--t0", "--mass", "--com-height"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN", "1e999"])
def test_solve_flag_not_finite__exits_2(capsys, flag, value):
    argv = ["solve", CFG, "--theta-s", "0", "--theta-p", "10", flag, value]
    code, _, err = run(capsys, *argv)
    assert code == 2 and one_line(err) and flag in err and "expected a finite number" in err


@pytest.mark.parametrize("flag", ["--theta-p-max", "--t0"])
def test_workspace_flag_not_finite__exits_2(capsys, flag):
    code, _, err = run(capsys, "workspace", CFG, flag, "nan")
    assert code == 2 and one_line(err) and "expected a finite number" in err


def test_theta_p_tiny_negative__parsed_then_refused_by_statics(capsys):
    code, _, err = run(capsys, "solve", CFG, "--theta-s", "0", "--theta-p", "-1e-300")
    assert code == 2 and one_line(err) and "expected one argument" not in err and "theta_p = " in err


def test_theta_s_negative__parsed_as_value(capsys):
    code, out, err = run(capsys, "solve", CFG, "--theta-s", "-20", "--theta-p", "20", "--json")
    assert code == 0 and err == "" and json.loads(out)["theta_s_deg"] == pytest.approx(-20)


# --- version, python -m, stdin --------------------------------------------------------------------

def test_version__prints_name_and_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out == "neckopt 0.1.0\n"


def test_python_dash_m__runs_the_cli():
    p = subprocess.run([sys.executable, "-m", "neckopt", "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout == "neckopt 0.1.0\n" and p.stderr == ""


def test_config_dash__reads_stdin(capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO(PROTOTYPE.read_text()))
    code, out, err = run(capsys, "config", "-", "--json")
    assert code == 0, err
    assert json.loads(out)["config"]["name"] == "gao2012"


# --- CSV input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("text,expect", [
    ("theta_s_deg,theta_p_deg\n0,10,5\n", "line 2: 3 fields; expected 2"),
    ("theta_s_deg,theta_p_deg,t0\n0,10,0.085\n0,10\n", "line 3: 2 fields; expected 3"),
    ("theta_s_deg,theta_p_deg,theta_p_deg\n0,10,10\n", "column 'theta_p_deg' appears twice"),
    ("theta_s_deg,theta_p_deg\n0,\"10\n", "line 2"),
])
def test_csv_malformed_rows__exits_2_names_line(capsys, tmp_path, text, expect):
    poses = tmp_path / "poses.csv"
    poses.write_text(text)
    code, _, err = run(capsys, "solve", CFG, "--poses", poses)
    assert code == 2 and one_line(err) and expect in err


def test_csv_utf8_bom__accepted(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_bytes("\ufefftheta_s_deg,theta_p_deg\n20,20\n".encode())
    code, out, err = run(capsys, "solve", CFG, "--poses", poses)
    assert code == 0 and err == "" and len(out.splitlines()) == 2


@pytest.mark.parametrize("data", [b"theta_s_deg,theta_p_deg\n0,1\xff\n", "theta_s_deg,theta_p_deg\n".encode("utf-16")])
def test_csv_not_utf8__exits_2(capsys, tmp_path, data):
    poses = tmp_path / "poses.csv"
    poses.write_bytes(data)
    code, _, err = run(capsys, "solve", CFG, "--poses", poses)
    assert code == 2 and one_line(err) and "not UTF-8" in err


def test_csv_too_large__exits_2_read_bounded(capsys, monkeypatch):
    monkeypatch.setattr(cli, "MAX_POSES_BYTES", 1024)
    code, _, err = run(capsys, "solve", CFG, "--poses", "/dev/zero")      # endless: must stop at the cap
    assert code == 2 and one_line(err) and "larger than" in err


# --- imports, figures, bench, packaged config -----------------------------------------------------

def test_import_neckopt__no_bench_scipy_optimize_or_matplotlib():
    code = ("import sys, neckopt\n"
            "heavy = [m for m in ('neckopt.bench', 'scipy.optimize', 'matplotlib') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "import neckopt.figures, matplotlib\n"
            "assert 'matplotlib.pyplot' not in sys.modules\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_figures__png_without_pyplot():
    import numpy as np
    from neckopt import figures
    ts, tp = np.linspace(0, 6, 4), np.linspace(0.1, 0.3, 3)
    png = figures.sum_max_maps(ts, tp, np.ones((3, 4, 4)), "t")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    margin = np.full((3, 4), np.nan)         # no pose with an equilibrium: still a figure, no warning
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert figures.polar_margin(ts, tp, margin, np.zeros((3, 4), bool), "t")[:4] == b"\x89PNG"


def test_bench_without_out__writes_nothing(capsys, monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("bench wrote a file without --out")
    monkeypatch.setattr(api, "write_atomic", forbidden)
    monkeypatch.setattr(api, "bench_run", lambda mech, quick, show: [])
    monkeypatch.setattr(api, "bench_machine", lambda: {})
    code, out, err = run(capsys, "bench")
    assert code == 0 and err == "" and "wrote" not in out


def test_packaged_prototype_config__identical_to_configs():
    assert api.PROTOTYPE_CONFIG.startswith(str(ROOT / "neckopt"))
    assert filecmp.cmp(api.PROTOTYPE_CONFIG, PROTOTYPE, shallow=False)


# --- errors that are not input --------------------------------------------------------------------

def test_internal_error__stays_a_traceback(monkeypatch):
    def bug(*a, **k):
        raise ZeroDivisionError("a real bug")
    monkeypatch.setattr(api, "solve", bug)
    with pytest.raises(ZeroDivisionError):
        main(["solve", CFG, "--theta-s", "0", "--theta-p", "10"])


def test_runtime_error_mentioning_interrupt__exits_130(capsys, monkeypatch):
    def casadi_swallowed(*a, **k):
        raise RuntimeError("Error in Function::call for 'solver' [IpoptInterface] ... KeyboardInterrupt")
    monkeypatch.setattr(api, "solve", casadi_swallowed)
    code, _, err = run(capsys, "solve", CFG, "--theta-s", "0", "--theta-p", "10")
    assert code == 130 and err == "interrupted\n"


def test_sigint_handler__restored_after_main(capsys):
    before = signal.getsignal(signal.SIGINT)
    run(capsys, "--version")
    assert signal.getsignal(signal.SIGINT) is before


def test_sigint_held_back_while_the_api_loads__in_every_thread_it_starts():
    """The command line imports nothing that starts a thread before _import_api holds SIGINT
    back (numpy's OpenBLAS does), so every thread of the loaded API keeps it blocked and a Ctrl-C
    during the import waits for the main thread instead of interrupting the import from another."""
    if not os.path.isdir("/proc/self/task"):
        pytest.skip("needs /proc (Linux)")
    code = ("import os, signal, sys\n"
            "import neckopt.cli as cli\n"
            "assert 'numpy' not in sys.modules, 'numpy before the handler'\n"
            "cli._import_api()\n"
            "def blocked(tid):\n"
            "    status = open(f'/proc/self/task/{tid}/status').read()\n"
            "    mask = int(status.split('SigBlk:')[1].split()[0], 16)\n"
            "    return bool(mask >> (signal.SIGINT - 1) & 1)\n"
            "tids = [t for t in os.listdir('/proc/self/task') if int(t) != os.getpid()]\n"
            "print(len(tids), all(blocked(t) for t in tids), blocked(os.getpid()))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    n, others, main_blocked = p.stdout.split()
    assert int(n) >= 1 and others == "True" and main_blocked == "False"


def _started(p: subprocess.Popen, timeout: float = 30.0) -> None:
    """Wait until the command line runs neckopt's own code (numpy, first imported under
    _import_api's held SIGINT, is mapped): a SIGINT before that lands in Python's own start-up
    (site, runpy), which no handler of ours can see, and a loaded machine can take 0.3 s there."""
    maps = f"/proc/{p.pid}/maps"
    end = time.monotonic() + timeout
    while os.path.exists(maps) and time.monotonic() < end and p.poll() is None:
        try:
            with open(maps) as f:
                if "numpy" in f.read():
                    return
        except OSError:
            return
        time.sleep(0.005)


@pytest.mark.parametrize("delay", [0.3, 1.0, 2.0])
def test_sigint_during_workspace__interrupted_exit_130(delay):
    env = {**os.environ, "NECKOPT_JIT": "0"}
    # A grid large enough to be still running at the latest delay (in the VM: NECKOPT_JIT=0).
    p = subprocess.Popen([sys.executable, "-m", "neckopt", "workspace", CFG, "--grid", "720x120", "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    _started(p)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("SIGINT ignored: still running 20 s later")
    assert (p.returncode, err) in ((130, "interrupted\n"), (0, "")), (p.returncode, err)


def test_workspace_failed_grid_poses__exits_1__summary_success_false(capsys):
    code, out, err = run(capsys, "workspace", CFG, "--grid", "2x2", "--model", "elastica", "--theta-p-max", "80",
                         "--quiet", "--json")
    d = json.loads(out)
    assert code == 1 and d["status"] == "failed" and d["success"] is False and d["failed_poses"] >= 1
    assert one_line(err) and "pose(s) failed, first at theta_s=" in err


def test_run_workspace_study_with_failed_poses__exits_1_folder_written(capsys, tmp_path):
    study = tmp_path / "ws.yaml"
    study.write_text(f"problem: workspace\nconfig: {PROTOTYPE}\noutput: out\nmodel: elastica\n"
                     "settings: {grid: 2x2, theta_p_max_deg: 80}\n")
    code, out, err = run(capsys, "run", study, "--quiet")
    assert code == 1 and one_line(err) and "grid pose(s) failed" in err
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["success"] is False


@pytest.mark.parametrize("argv", [
    ["workspace", "{heavy}", "--grid", "6x2", "--quiet", "--out", "{tmp}/ws"],
    ["solve", "{heavy}", "--theta-s", "20", "--theta-p", "20", "--json"],
    ["workspace", CFG, "--grid", "4x2", "--quiet", "--model", "elastica", "--theta-p-max", "80", "--out", "{tmp}/e"],
])
def test_no_numpy_warnings__runtime_warning_as_error(tmp_path, write_config, argv):
    heavy = write_config("  mass: 0.05 ", "  mass: [0.05, 50] ", name="heavy.yaml")   # no equilibrium for most
    argv = [a.format(heavy=heavy, tmp=tmp_path) for a in argv]
    p = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "neckopt", *argv],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 1) and "Warning" not in p.stderr and "Traceback" not in p.stderr, p.stderr
