"""Hostile configs and study files (issue 12): each is refused with one short line, fast, with
bounded memory, and through the CLI with exit 2 and no traceback."""
import io
import sys
import time
import tracemalloc

import pytest

from neckopt import ConfigError, load_config
from neckopt.cli import main
from neckopt.config import MAX_FILE_BYTES, load_config_text, load_study

from conftest import PROTOTYPE, ROOT


def refused(path, *, seconds=2.0):
    """The ConfigError message of loading `path`, asserting one line of at most 300 characters."""
    start = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert time.perf_counter() - start < seconds
    msg = str(err.value)
    assert "\n" not in msg and len(msg) <= 300, msg
    return msg


def cli_refuses(capsys, path):
    assert main(["config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and len(err) <= 310
    return err


def alias_bomb(levels=9, width=9):
    rows = ["[" + ",".join(["x"] * width) + "]"]
    rows += ["[" + ",".join([f"*a{i}"] * width) + "]" for i in range(levels - 1)]
    return "[" + ", ".join(f"&a{i} {row}" for i, row in enumerate(rows)) + "]"


def test_yaml_alias_bomb__refused_fast_with_bounded_memory(write_config, capsys):
    bomb = alias_bomb()
    assert len(bomb) < 500           # 9**9 = 387 million x's once expanded
    path = write_config("gravity: 9.81", f"gravity: {bomb}")
    tracemalloc.start()
    try:
        msg = refused(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "aliases" in msg and str(path) in msg
    assert peak < 20e6
    cli_refuses(capsys, path)


def test_yaml_alias__refused_even_when_small(write_config):
    path = write_config("  base_radius: 0.06 ", "  base_radius: &r 0.06 ", append="extra: *r\n")
    assert "aliases (*name) are not accepted" in refused(path)


def test_duplicate_yaml_key__error_names_key_and_line(write_config, capsys):
    path = write_config("  rate: 4153 ", "  rate: 4153 \n  rate: 5000 ")
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if "rate: 5000" in t)
    msg = refused(path)
    assert "duplicate key 'rate'" in msg and f"line {line}" in msg
    cli_refuses(capsys, path)


@pytest.mark.parametrize("value", ["1" + "0" * 400, "0x" + "f" * 400, "-" + "9" * 330])
def test_integer_beyond_float_range__expected_a_finite_number(write_config, capsys, value):
    path = write_config("  rate: 4153 ", f"  rate: {value} ")
    msg = refused(path)
    assert "spring.rate = <integer of ~" in msg and "expected a positive number (N/m)" in msg
    cli_refuses(capsys, path)


def test_megabyte_digit_string__refused_quickly(write_config, capsys):
    path = write_config("gravity: 9.81", "gravity: " + "7" * 1_000_000)
    assert f"larger than {MAX_FILE_BYTES} bytes" in refused(path, seconds=0.5)
    cli_refuses(capsys, path)


def test_long_digit_string_under_the_size_cap__refused_naming_the_key(write_config):
    digits = MAX_FILE_BYTES - 2000
    path = write_config("gravity: 9.81", "gravity: " + "7" * digits)
    assert path.stat().st_size <= MAX_FILE_BYTES
    assert f"gravity = <integer of {digits} characters>: expected a positive number" in refused(path)


def test_long_plain_string__number_check_does_not_backtrack(write_config):
    path = write_config("gravity: 9.81", "gravity: " + "7" * (MAX_FILE_BYTES - 2000) + "x")
    assert "gravity = '7777" in refused(path)


def test_file_over_the_size_cap__refused(write_config):
    path = write_config(append="# " + "x" * MAX_FILE_BYTES + "\n")
    assert f"larger than {MAX_FILE_BYTES} bytes" in refused(path)


def test_worst_case_file_under_the_size_cap__parsed_or_refused_within_seconds(tmp_path):
    # Dense block sequences are the slowest YAML per byte for the pure-Python parser.
    path = tmp_path / "dense.yaml"
    path.write_text("gravity:\n" + "- 1\n" * (MAX_FILE_BYTES // 4 - 4))
    assert "gravity = [1, 1, 1" in refused(path, seconds=5.0)


def test_dev_zero_as_config__one_line_quickly(capsys):
    assert "larger than" in refused("/dev/zero")
    cli_refuses(capsys, "/dev/zero")


def test_directory_as_config__one_line(tmp_path):
    assert "cannot read" in refused(tmp_path)


@pytest.mark.parametrize("encoding,expect", [("utf-16", "not UTF-8 text (UTF-16?)"),
                                             ("utf-16-le", "(UTF-16?)"), ("latin-1", "not UTF-8 text")])
def test_non_utf8_file__one_line(tmp_path, capsys, encoding, expect):
    path = tmp_path / "c.yaml"
    path.write_bytes(PROTOTYPE.read_text().replace("name: gao2012", "name: gao2012é").encode(encoding))
    assert expect in refused(path)
    cli_refuses(capsys, path)


def test_utf8_bom__accepted(tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + PROTOTYPE.read_bytes())
    assert load_config(path).digest == load_config(PROTOTYPE).replace(source=str(path)).digest


@pytest.mark.parametrize("value", ["!!binary aGVsbG8=", "2020-01-01", "2020-01-01 10:00:00",
                                   "!!set {a, b}", "!!python/object/apply:os.system [echo hi]",
                                   "!!omap [a: 1]", "!local 5", "!!python/name:sys.exit",
                                   # text that does not fit its (explicit or resolved) type
                                   "!!float abc", "!!bool maybe", "0x_", "0b_", "2020-02-30", "!!timestamp x"])
@pytest.mark.parametrize("key,old,expect", [
    ("gravity", "gravity: 9.81", "expected a positive number (m/s^2)"),
    ("name", "name: gao2012", "expected printable text"),
])
def test_binary_dates_sets_python_tags__refused_as_wrong_type(write_config, capsys, value, key, old, expect):
    path = write_config(old, f"{key}: {value}")
    msg = refused(path)
    assert f"{key} = " in msg and expect in msg
    cli_refuses(capsys, path)


def test_2000_deep_nesting__one_line(write_config, capsys):
    path = write_config("gravity: 9.81", "gravity: " + "[" * 2000 + "]" * 2000)
    assert "nesting deeper than" in refused(path)
    cli_refuses(capsys, path)


def test_surrogate_in_name__refused_as_not_printable(write_config, capsys):
    path = write_config("name: gao2012", 'name: "gao\\udc80"')
    msg = refused(path)
    assert "name = 'gao\\udc80': expected printable text" in msg
    err = cli_refuses(capsys, path)
    assert "printable" in err


@pytest.mark.parametrize("old,new,expect", [
    ("  youngs_modulus: 196.5e9", "  youngs_modulus: 1.0e-320", "derived beta0 = 0 from spring.youngs_modulus"),
    ("  wire_diameter: 0.00376", "  wire_diameter: 1.0e-200",
     "derived second moment I = 0 from spring.wire_diameter"),
    ("  rate: 4153 ", "  rate: 1.0e-320 ", "derived critical load / F2 = inf from spring.rate = 1e-320"),
    ("  rate: 4153 ", "  rate: 5.0e-324 ", "derived F2 = 0 from spring.rate"),
    ("  youngs_modulus: 196.5e9", "  youngs_modulus: 1.0e+308", "derived beta0 = "),
    ("  # flexural_rigidity: 0.2321", "  flexural_rigidity: 1.0e-320",
     "derived buckling parameter x = inf from spring.rate"),
    ("  mass: 0.05 ", "  mass: 1.0e+308 ", "derived payload weight m g = inf"),
])
def test_extreme_values__derived_quantities_finite_and_positive(write_config, capsys, old, new, expect):
    path = write_config(old, new)
    assert expect in refused(path)
    cli_refuses(capsys, path)


def test_extreme_values__checked_for_every_mapping(mech):
    from neckopt.config import mechanism_from_dict
    raw = mech.as_dict()
    raw["spring"]["wire_diameter"] = 1e-200
    with pytest.raises(ConfigError, match="derived second moment I"):
        mechanism_from_dict(raw)


def test_huge_values__message_is_truncated(write_config):
    path = write_config("gravity: 9.81", "gravity: [" + ", ".join(["123456789"] * 5000) + "]")
    msg = refused(path)
    assert "gravity = [123456789, " in msg and "..." in msg


# --- load_config_text and stdin ----------------------------------------------------------------

def test_load_config_text__same_as_the_file():
    assert load_config_text(PROTOTYPE.read_text(), str(PROTOTYPE)) == load_config(PROTOTYPE)


def test_load_config_dash__reads_stdin(monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(PROTOTYPE.read_bytes())))
    m = load_config("-")
    assert m.source == "<stdin>" and m.digest == load_config(PROTOTYPE).digest   # the YAML names it


def test_load_config_dash__stdin_size_is_capped(monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO("#" * (2 * MAX_FILE_BYTES)))
    with pytest.raises(ConfigError, match="<stdin>: larger than"):
        load_config("-")


# --- study files ---------------------------------------------------------------------------------

def study(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def study_refused(path):
    with pytest.raises(ConfigError) as err:
        load_study(path)
    msg = str(err.value)
    assert "\n" not in msg and len(msg) <= 300, msg
    return msg


CFG = f"config: {PROTOTYPE}\noutput: out\n"


@pytest.mark.parametrize("problem,settings,expect", [
    ("workspace", "{t0: abc}", "settings.t0 = 'abc': expected a positive number (m)"),
    ("workspace", "{t0: -0.08}", "settings.t0 = -0.08"),
    ("workspace", "{theta_p_max_deg: 90}", "settings.theta_p_max_deg = 90"),
    ("workspace", "{theta_p_max_deg: .nan}", "settings.theta_p_max_deg = NaN"),
    ("workspace", "{grid: 1000000x1000000}", "settings.grid = '1000000x1000000': expected NSxNP"),
    ("workspace", "{grid: 2000x2000}", "NS*NP <= 2000000"),
    ("workspace", "{grid: 0x30}", "settings.grid = 48"),
    ("workspace", "{grid: 72 by 30}", "settings.grid = '72 by 30'"),
    ("design", "{objective: average, measure: sum, start: 0.05}", "settings.start = 0.05"),
    ("design", "{objective: average, measure: sum, start: [0.05, -1]}", "settings.start = [0.05, -1]"),
    ("design", "{objective: average, measure: sum, starts: [0.05, 0.06]}", "settings.starts = [0.05, 0.06]"),
    ("design", "{objective: average, measure: sum, surface_grid: 100000}", "settings.surface_grid = 100000"),
    ("design", "{objective: average, measure: sum, surface_grid: 1}", "an integer in [2, 201]"),
    ("design", "{objective: mean, measure: sum}", "settings.objective = 'mean': expected average or minmax"),
    ("design", "{objective: average, measure: total}", "settings.measure = 'total': expected sum or max"),
    ("design", "{measure: sum}", "missing key 'settings.objective'"),
    ("validation", "{designs: 'no'}", "settings.designs = 'no': expected true or false"),
    ("validation", "{designs: 1}", "settings.designs = 1"),
])
def test_study_settings_of_wrong_type_or_range__one_line(tmp_path, capsys, problem, settings, expect):
    path = study(tmp_path, f"problem: {problem}\n{CFG}settings: {settings}\n")
    assert expect in study_refused(path)
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1


def test_study_settings__valid_values_are_cleaned(tmp_path):
    s = load_study(study(tmp_path, f"problem: workspace\n{CFG}settings: {{t0: 0.08, grid: 36X10}}\n"))
    assert s.setting("grid") == "36x10" and s.setting("t0") == 0.08
    s = load_study(study(tmp_path, f"problem: design\n{CFG}settings: {{objective: minmax, measure: max, "
                                   "starts: [[0.05, 0.06], [0.06, 0.05]], surface_grid: 201}\n"))
    assert s.setting("starts") == ((0.05, 0.06), (0.06, 0.05)) and s.setting("surface_grid") == 201
    s = load_study(study(tmp_path, f"problem: validation\n{CFG}settings: {{designs: no}}\n"))
    assert s.setting("designs") is False


@pytest.mark.parametrize("model", ["linear", "elastica", "rod"])
def test_study_model__linear_elastica_rod_accepted(tmp_path, model):
    assert load_study(study(tmp_path, f"problem: workspace\n{CFG}model: {model}\n")).model == model


def test_study_model__other_refused(tmp_path):
    assert "model = 'beam': expected linear, elastica or rod" in study_refused(
        study(tmp_path, f"problem: workspace\n{CFG}model: beam\n"))


def test_suite_that_lists_itself__refused_naming_the_cycle(tmp_path, capsys):
    path = study(tmp_path, "problem: suite\nstudies: [s.yaml]\n")
    assert "a cycle of suites (s.yaml -> s.yaml)" in study_refused(path)
    assert main(["run", str(path)]) == 2 and "cycle" in capsys.readouterr().err


def test_suite_cycle_through_another__refused_naming_the_cycle(tmp_path):
    (tmp_path / "sub").mkdir()
    study(tmp_path, "problem: suite\nstudies: [../a.yaml]\n", "sub/b.yaml")
    a = study(tmp_path, "problem: suite\nstudies: [sub/b.yaml]\n", "a.yaml")
    assert "a cycle of suites (a.yaml -> b.yaml -> a.yaml)" in study_refused(a)


def test_suite_listing_one_study_twice__is_not_a_cycle(tmp_path):
    study(tmp_path, f"problem: workspace\n{CFG}", "w.yaml")
    s = load_study(study(tmp_path, "problem: suite\nstudies: [w.yaml, ./w.yaml]\n", "a.yaml"))
    assert s.studies == (tmp_path / "w.yaml",) * 2


def test_suite_with_missing_study_file__one_line(tmp_path, capsys):
    path = study(tmp_path, "problem: suite\nstudies: [nope.yaml]\n")
    assert "studies = 'nope.yaml': no such study file" in study_refused(path)
    assert main(["run", str(path)]) == 2 and capsys.readouterr().err.count("\n") == 1


def test_suite_with_a_bad_study_deep_inside__refused_at_load(tmp_path):
    study(tmp_path, f"problem: workspace\n{CFG}settings: {{grid: 9x0}}\n", "w.yaml")
    study(tmp_path, "problem: suite\nstudies: [w.yaml]\n", "b.yaml")
    assert "w.yaml: settings.grid = '9x0'" in study_refused(study(tmp_path, "problem: suite\nstudies: [b.yaml]\n"))


def test_shipped_study_files__all_load():
    for path in sorted((ROOT / "problems").glob("*.yaml")):
        load_study(path)


# --- seeded mutations ------------------------------------------------------------------------------

TOKENS = ["[", "]", "{", "}", ":", "-", "&a", "*a", "!!set", "!!binary", "!!python/object:os.system", "2020-01-01",
          "1" + "0" * 400, "\\udc80", '"', "'", "\t", "\n", " ", "null", ".nan", "yes", "'no'", "0x1f", "1:30",
          "<<:", "? ", "#", "\x00", "%YAML 1.1\n", "---\n", "!foo", "0x_", "2020-02-30", "!!float ", "!!bool "]


def mutate(text, rng):
    chars = list(text)
    for _ in range(rng.randint(1, 6)):
        i = rng.randrange(len(chars))
        op = rng.random()
        if op < 0.4:
            chars.insert(i, rng.choice(TOKENS))
        elif op < 0.7:
            del chars[i:i + rng.randint(1, 20)]
        else:
            chars[i] = rng.choice(TOKENS)
    return "".join(chars)


def test_mutated_configs__load_or_one_line_error():
    import random
    rng, base = random.Random(2012), PROTOTYPE.read_text()
    for _ in range(400):
        try:
            load_config_text(mutate(base, rng), "m.yaml")
        except ConfigError as err:
            assert "\n" not in str(err) and len(str(err)) <= 300, str(err)


def test_mutated_study_files__load_or_one_line_error(tmp_path):
    import random
    rng = random.Random(12)
    (tmp_path / "w.yaml").write_text(f"problem: workspace\n{CFG}")
    bases = [f"problem: design\n{CFG}model: linear\nsettings:\n  objective: average\n  measure: sum\n"
             "  start: [0.05, 0.06]\n  surface_grid: 20\n",
             f"problem: workspace\n{CFG}settings: {{grid: 72x30, t0: 0.085, theta_p_max_deg: 20}}\n",
             f"problem: validation\n{CFG}settings: {{designs: false}}\n",
             "problem: suite\nstudies: [w.yaml, s.yaml]\n"]
    path = tmp_path / "s.yaml"
    for _ in range(400):
        path.write_bytes(mutate(rng.choice(bases), rng).encode("utf-8", "surrogatepass"))
        try:
            load_study(path)
        except ConfigError as err:
            assert "\n" not in str(err) and len(str(err)) <= 300, str(err)
