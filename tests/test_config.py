"""Config validation: every bad value is one line naming file, key, value and what was expected."""
import pytest

from neckopt import ConfigError, load_config
from neckopt.cli import main

BAD = [
    ("  rate: 4153 ", "  rate: -4153 ", "spring.rate = -4153"),
    ("  rate: 4153 ", "  rate: stiff ", "spring.rate = 'stiff'"),
    ("  coil_radius: 0.02273", "  coil_radius: 0", "spring.coil_radius = 0"),
    ("  youngs_modulus: 196.5e9", "  youngs_modulus: -1.0", "spring.youngs_modulus"),
    ("  wire_diameter: 0.00376", "  wire_diameter: 0.05", "spring.wire_diameter = 0.05"),
    ("  t0: 0.085", "  t0: 0.2", "pose.t0 = 0.2"),
    ("  base_radius: 0.06 ", "  base_radius: -0.06 ", "geometry.base_radius = -0.06"),
    ("  mass: 0.05 ", "  mass: [0.3, 0.1] ", "payload.mass = [0.3, 0.1]"),
    ("  mass: 0.05 ", "  mass: [0.1, 0.2, 0.3] ", "payload.mass"),
    ("  com_height: 0.0 ", "  com_height: [0.1, 0.0] ", "payload.com_height"),
    ("  tension_max: null ", "  tension_max: -5 ", "limits.tension_max = -5"),
    ("  tension_min: 0.0 ", "  tension_min: -1 ", "limits.tension_min = -1"),
    ("  theta_p_max_deg: 20 ", "  theta_p_max_deg: 95 ", "workspace.theta_p_max_deg = 95"),
    ("  base_radius_bounds: [0.03, 0.08]", "  base_radius_bounds: [0.08, 0.03]", "design.base_radius_bounds"),
    ("  nodes: 16 ", "  nodes: 2 ", "elastica.nodes = 2"),
    ("  rate: 4153 ", "  rat: 4153 ", "did you mean 'spring.rate'"),
    ("gravity: 9.81", "gravty: 9.81", "did you mean 'gravity'"),
    ("pose:\n  t0: 0.085 ", "pose: 0.085\n# ", "pose = 0.085: expected a mapping"),
    ("  pitch: 0.0195 ", "", "missing key 'spring.pitch'"),
    ("payload:", "payload: [", "YAML syntax error"),
]


@pytest.mark.parametrize("old,new,expect", BAD)
def test_bad_config__one_line_error_naming_key(write_config, old, new, expect):
    path = write_config(old, new)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    msg = str(err.value)
    assert expect in msg and str(path) in msg and "\n" not in msg


@pytest.mark.parametrize("old,new,expect", BAD[:6])
def test_bad_config__cli_exits_2_without_traceback(write_config, capsys, old, new, expect):
    path = write_config(old, new)
    assert main(["solve", str(path), "--theta-s", "20", "--theta-p", "20"]) == 2
    err = capsys.readouterr().err
    assert expect in err and "Traceback" not in err and err.count("\n") == 1


def test_missing_file__exits_2(capsys):
    assert main(["config", "no/such.yaml"]) == 2
    assert "no/such.yaml" in capsys.readouterr().err


def test_prototype__loads_with_paper_values(mech):
    assert mech.spring.beta0 == pytest.approx(0.2382, abs=5e-5)   # from the formula, not the printed 0.2321
    assert mech.payload.nominal == (0.05, 0.0) and not mech.payload.is_set


def test_payload_range__nominal_is_lower_end(write_config):
    m = load_config(write_config("  mass: 0.05 ", "  mass: [0.05, 0.5] "))
    assert m.payload.is_set and m.payload.nominal == (0.05, 0.0) and m.payload.mass == (0.05, 0.5)


def test_flexural_rigidity_override__is_used(write_config):
    m = load_config(write_config("  # flexural_rigidity: 0.2321", "  flexural_rigidity: 0.2321"))
    assert m.spring.beta0 == 0.2321
