"""Output paths (issue 12): checked before any computation, written atomically, never outside --out."""
import os
import stat

import pytest

from neckopt import api
from neckopt.config import InputError
from neckopt.report import check_output_dir, check_output_file, write_atomic, write_files

from conftest import PROTOTYPE, run

CFG = str(PROTOTYPE)



@pytest.fixture
def no_compute(monkeypatch):
    """Make every computation fail the test: bad output paths must be refused before any."""
    def forbidden(*a, **k):
        raise AssertionError("computed before the output path was checked")
    for name in ("workspace", "solve_poses", "design", "bench_run"):
        monkeypatch.setattr(api, name, forbidden)
    monkeypatch.setattr("neckopt.study.analyse", forbidden)


def poses_csv(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("theta_s_deg,theta_p_deg\n0,10\n")
    return path


def one_line_2(code, err, expect):
    assert code == 2 and expect in err and err.count("\n") == 1 and "Traceback" not in err


def test_out_regular_file_as_folder__exits_2__before_computing(capsys, tmp_path, no_compute):
    out = tmp_path / "report"
    out.write_text("keep me")
    code, _, err = run(capsys, "workspace", CFG, "--out", out)
    one_line_2(code, err, "is a regular file; expected a folder")
    assert out.read_text() == "keep me"


def test_out_under_regular_file__exits_2__before_computing(capsys, tmp_path, no_compute):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run(capsys, "design", CFG, "--objective", "average", "--measure", "sum",
                       "--out", blocker / "sub" / "dir")
    one_line_2(code, err, "is not a folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file modes")
def test_out_unwritable_folder__exits_2__before_computing(capsys, tmp_path, no_compute):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, _, err = run(capsys, "workspace", CFG, "--out", locked)
        one_line_2(code, err, "not writable")
        code, _, err = run(capsys, "solve", CFG, "--poses", poses_csv(tmp_path), "--out", locked / "new" / "o.csv")
        one_line_2(code, err, "not writable")
    finally:
        locked.chmod(0o700)


def test_out_unwritable_folder__exits_2__access_denied_even_as_root(capsys, tmp_path, no_compute, monkeypatch):
    # The chmod test above cannot run as root; this one checks the same refusal through the
    # access test that decides it.
    locked = tmp_path / "locked"
    locked.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if os.fspath(p) == str(locked) else real(p, mode))
    code, _, err = run(capsys, "workspace", CFG, "--out", locked)
    one_line_2(code, err, f"{locked}: folder is not writable")
    code, _, err = run(capsys, "workspace", CFG, "--out", locked / "a" / "b")
    one_line_2(code, err, f"{locked} is not writable")


def test_out_symlink_target_file__exits_2__link_and_target_untouched(capsys, tmp_path, no_compute):
    target = tmp_path / "target.csv"
    target.write_text("keep me")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    code, _, err = run(capsys, "solve", CFG, "--poses", poses_csv(tmp_path), "--out", link)
    one_line_2(code, err, "symbolic link")
    assert link.is_symlink() and target.read_text() == "keep me"


def test_out_fifo_target_file__exits_2__still_a_fifo(capsys, tmp_path, no_compute):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    code, _, err = run(capsys, "solve", CFG, "--poses", poses_csv(tmp_path), "--out", fifo)
    one_line_2(code, err, "not a regular file (a FIFO)")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_out_folder_holding_symlinked_report_file__exits_2__before_computing(capsys, tmp_path, no_compute):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "elsewhere.json").write_text("keep me")
    (out / "summary.json").symlink_to(tmp_path / "elsewhere.json")
    code, _, err = run(capsys, "workspace", CFG, "--out", out)
    one_line_2(code, err, "summary.json: is a symbolic link")
    assert (tmp_path / "elsewhere.json").read_text() == "keep me"


def test_bench_out_symlink__exits_2__before_computing(capsys, tmp_path, no_compute):
    link = tmp_path / "bench.md"
    link.symlink_to(tmp_path / "nowhere.md")
    code, _, err = run(capsys, "bench", "--quick", "--out", link)
    one_line_2(code, err, "symbolic link")


@pytest.mark.parametrize("make", ["symlink", "fifo", "folder"])
def test_write_atomic__refuses_non_regular_target__nothing_left_behind(tmp_path, make):
    target = tmp_path / "t"
    if make == "symlink":
        (tmp_path / "real").write_text("keep me")
        target.symlink_to(tmp_path / "real")
    elif make == "fifo":
        os.mkfifo(target)
    else:
        target.mkdir()
    with pytest.raises(InputError):
        write_atomic(target, "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({"t"} | ({"real"} if make == "symlink" else set()))
    if make == "symlink":
        assert (tmp_path / "real").read_text() == "keep me" and target.is_symlink()


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_write_atomic__mode_666_minus_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "new.txt", "x")
        (tmp_path / "old.txt").write_text("old")
        write_atomic(tmp_path / "old.txt", "replaced")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "new.txt").st_mode) == mode
    assert stat.S_IMODE(os.stat(tmp_path / "old.txt").st_mode) == mode


def test_write_atomic__error__temp_removed_old_content_kept(tmp_path, monkeypatch):
    path = tmp_path / "data.txt"
    path.write_text("old")

    def fail(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        write_atomic(path, "new")
    assert [p.name for p in tmp_path.iterdir()] == ["data.txt"] and path.read_text() == "old"


def test_write_files__one_bad_target__none_written(tmp_path):
    (tmp_path / "b.txt").symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError):
        write_files(tmp_path, {"a.txt": "1", "b.txt": "2"})
    assert not (tmp_path / "a.txt").exists()


@pytest.mark.parametrize("name", ["../x", "a/b", "/abs/path", ".hidden", ".."])
def test_config_name_path_like__several_configs_out__exits_2_names_key(capsys, tmp_path, write_config, no_compute,
                                                                       name):
    bad = write_config("name: gao2012", f"name: '{name}'", name="bad.yaml")
    out = tmp_path / "out"
    code, _, err = run(capsys, "workspace", CFG, bad, "--out", out)
    one_line_2(code, err, "name = ")
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_several_configs__second_fails__out_untouched(capsys, tmp_path, write_config, monkeypatch):
    other = write_config("name: gao2012", "name: other", name="other.yaml")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("keep me")
    calls = []

    def workspace(mech, *a, **k):
        calls.append(mech.name)
        if len(calls) == 2:
            raise InputError(f"{mech.name}: refused")
        return object()       # never written: writing starts after every config is computed
    monkeypatch.setattr(api, "workspace", workspace)
    code, _, err = run(capsys, "workspace", CFG, other, "--out", out)
    one_line_2(code, err, "other: refused")
    assert calls == ["gao2012", "other"] and [p.name for p in out.iterdir()] == ["keep.txt"]


def test_study_output_under_file__exits_2__before_computing(capsys, tmp_path, no_compute):
    (tmp_path / "blocker").write_text("x")
    study = tmp_path / "ws.yaml"
    study.write_text(f"problem: workspace\nconfig: {PROTOTYPE}\noutput: blocker/ws\nsettings: {{grid: 4x2}}\n")
    code, _, err = run(capsys, "run", study)
    one_line_2(code, err, "is not a folder")


def test_study_suite_listing_itself__exits_2(capsys, tmp_path, no_compute):
    suite = tmp_path / "suite.yaml"
    suite.write_text("problem: suite\nstudies: [suite.yaml]\n")
    code, _, err = run(capsys, "run", suite)
    one_line_2(code, err, "cycle")


def test_check_output__new_paths_accepted(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert check_output_file(tmp_path / "a" / "f.csv") == tmp_path / "a" / "f.csv"
    assert not (tmp_path / "a").exists()      # checking creates nothing


def test_workspace_out__writes_exactly_the_checked_files_mode_from_umask(capsys, tmp_path):
    out = tmp_path / "ws"
    old = os.umask(0o022)
    try:
        code, _, err = run(capsys, "workspace", CFG, "--grid", "6x2", "--quiet", "--out", out)
    finally:
        os.umask(old)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted(api.WORKSPACE_FILES)
    assert all(stat.S_IMODE(os.stat(p).st_mode) == 0o644 for p in out.iterdir())
