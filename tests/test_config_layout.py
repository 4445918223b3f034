"""General cable layouts in the config (SPEC 5 "Layout"): keys, validation, Mechanism fields."""
import math

import numpy as np
import pytest

from neckopt import ConfigError, load_config
from neckopt.cli import main
from neckopt.config import PAPER_CABLE_ANGLES, ROD_NODES, Mechanism, mechanism_from_dict

from conftest import PROTOTYPE, ROOT

#: configs/gao2012.yaml's digest before the layout keys existed (results/ carry it).
GAO2012_DIGEST = "e9e1f8acf4f5"


def geometry(write_config, lines: str):
    """The prototype with `lines` added under geometry:."""
    return write_config("  base_radius: 0.06 ", lines + "\n  base_radius: 0.06 ")


def refused(path) -> str:
    with pytest.raises(ConfigError) as err:
        load_config(path)
    msg = str(err.value)
    assert "\n" not in msg and len(msg) <= 300 and str(path) in msg
    return msg


def test_paper_layout__digest_unchanged(mech):
    assert mech.digest == GAO2012_DIGEST
    assert set(mech.as_dict()) == {"name", "gravity", "spring", "geometry", "payload", "pose", "workspace",
                                   "limits", "design", "elastica"}
    assert set(mech.as_dict()["geometry"]) == {"base_radius", "platform_radius"}


def test_paper_layout__defaults(mech):
    assert mech.n_cables == 4 and mech.is_paper_layout
    assert mech.cable_angles == PAPER_CABLE_ANGLES == mech.platform_angles
    assert mech.base_radii is None and mech.platform_radii is None
    assert mech.base_radii_all == (0.06,) * 4 and mech.platform_radii_all == (0.05,) * 4
    assert mech.rod_nodes == ROD_NODES == 40 and mech.cable_stiffness is None
    assert mech.spring.torsional_rigidity is None


def test_paper_layout__anchors_are_the_papers_A1_to_A4(mech):
    a, b = mech.base_radius, mech.platform_radius
    paper = np.array([[0, -1, 0, 1], [1, 0, -1, 0], [0, 0, 0, 0]], dtype=float)
    assert mech.base_anchors().shape == (3, 4)
    assert np.abs(mech.base_anchors() - a * paper).max() <= 1e-15
    assert np.abs(mech.platform_anchors() - b * paper).max() <= 1e-15


def test_paper_layout_written_out__same_mechanism_and_digest(write_config, mech):
    path = geometry(write_config, "  cable_angles_deg: [90, 180, 270, 0]\n  platform_angles_deg: [90, 180, 270, 0]")
    m = load_config(path)
    assert m.replace(source=mech.source) == mech and m.digest == GAO2012_DIGEST


def test_paper_angles_modulo_360__still_the_paper_layout(write_config):
    m = load_config(geometry(write_config, "  cable_angles_deg: [450, -180, -90, 360]"))
    assert m.is_paper_layout


@pytest.mark.parametrize("name,angles", [("tri120", (90, 210, 330)), ("hex60", (90, 150, 210, 270, 330, 30))])
def test_shipped_layouts__load_with_cable_1_on_plus_y(capsys, name, angles):
    m = load_config(ROOT / "configs" / f"{name}.yaml")
    assert m.name == name and m.n_cables == len(angles) and not m.is_paper_layout
    assert m.cable_angles == tuple(math.radians(d) for d in angles) == m.platform_angles
    A = m.base_anchors()
    assert np.allclose(A[:, 0], [0, 0.06, 0], atol=1e-15)
    assert np.allclose(np.linalg.norm(A, axis=0), 0.06)
    assert np.allclose(np.linalg.norm(m.platform_anchors(), axis=0), 0.05)
    # neighbours equally spaced: the chord between consecutive anchors is the same for every pair
    chords = np.linalg.norm(A - np.roll(A, -1, axis=1), axis=0)
    assert np.allclose(chords, 2 * 0.06 * math.sin(math.pi / len(angles)))
    assert main(["config", str(ROOT / "configs" / f"{name}.yaml")]) == 0
    assert "cable_angles_deg" in capsys.readouterr().out


def test_half_plane_layout__refused_gap_of_exactly_180(write_config):
    msg = refused(geometry(write_config, "  cable_angles_deg: [0, 90, 180]"))
    assert "geometry.cable_angles_deg = [0, 90, 180]" in msg
    assert "the cables can only pull, so they cannot hold the spine bending away from them" in msg


@pytest.mark.parametrize("angles", ["[10, 20, 30]", "[0, 45, 90, 135, 180]", "[-90, 0, 90]"])
def test_half_plane_layout__refused_for_other_open_sides(write_config, angles):
    assert "cannot hold the spine" in refused(geometry(write_config, f"  cable_angles_deg: {angles}"))


@pytest.mark.parametrize("angles", ["[0, 120, 240]", "[0, 179, 181]", "[90, 210, 330]"])
def test_spread_layout__accepted(write_config, angles):
    assert load_config(geometry(write_config, f"  cable_angles_deg: {angles}")).n_cables == 3


@pytest.mark.parametrize("lines,expect", [
    ("  cable_angles_deg: [0, 180]", "geometry.cable_angles_deg = [0, 180]: expected a list of 3 to 64"),
    ("  cable_angles_deg: 90", "geometry.cable_angles_deg = 90"),
    ("  cable_angles_deg: [0, 120, .nan]", "geometry.cable_angles_deg = [0, 120, NaN]"),
    ("  cable_angles_deg: [0, 120, x]", "finite angles"),
    ("  platform_angles_deg: [0, 120, 240]", "geometry.platform_angles_deg = [0, 120, 240]: expected 4 values"),
    ("  cable_angles_deg: [0, 120, 240, 360]", "cables 1 and 4 share a base anchor"),
    ("  platform_angles_deg: [0, 90, 180, 90.0000000000001]", "cables 2 and 4 share a platform anchor"),
])
def test_bad_layout__one_line_naming_key(write_config, lines, expect):
    assert expect in refused(geometry(write_config, lines))


@pytest.mark.parametrize("old,new,expect", [
    ("  base_radius: 0.06 ", "  base_radius: [0.06, 0.06, 0.06] ",
     "geometry.base_radius = [0.06, 0.06, 0.06]: expected 4"),
    ("  platform_radius: 0.05 ", "  platform_radius: [0.05, 0.05, 0.05, -0.05] ", "geometry.platform_radius = [0.05"),
    ("  base_radius: 0.06 ", "  base_radius: [] ", "one positive number per cable"),
])
def test_bad_radius_list__one_line(write_config, old, new, expect):
    assert expect in refused(write_config(old, new))


def test_per_cable_radii__stored_with_their_mean(write_config):
    m = load_config(write_config("  base_radius: 0.06 ", "  base_radius: [0.05, 0.06, 0.07, 0.08] "))
    assert m.base_radii == (0.05, 0.06, 0.07, 0.08) and m.base_radius == pytest.approx(0.065)
    assert m.base_radii_all == m.base_radii and m.platform_radii is None and not m.is_paper_layout
    assert np.allclose(m.base_anchors()[:, 3], [0.08, 0, 0]) and np.allclose(m.base_anchors()[:, 0], [0, 0.05, 0])
    assert m.as_dict()["geometry"]["base_radius"] == [0.05, 0.06, 0.07, 0.08]


def test_same_angle_different_radii__distinct_anchors_accepted(write_config):
    path = write_config("  base_radius: 0.06 ", "  cable_angles_deg: [0, 0, 120, 240]\n"
                                                "  base_radius: [0.05, 0.06, 0.06, 0.06] ")
    msg = refused(path)      # the platform's anchors, one radius for all, coincide
    assert "geometry.cable_angles_deg = [0, 0, 120, 240]: cables 1 and 2 share a platform anchor" in msg
    path = write_config("  platform_radius: 0.05 ", "  platform_radius: [0.04, 0.05, 0.05, 0.05] ",
                        name="both.yaml")
    path.write_text(path.read_text().replace("  base_radius: 0.06 ", "  cable_angles_deg: [0, 0, 120, 240]\n"
                                                                     "  base_radius: [0.05, 0.06, 0.06, 0.06] "))
    assert load_config(path).n_cables == 4


def test_turned_platform__own_anchors_and_not_the_paper_layout(write_config):
    m = load_config(geometry(write_config, "  platform_angles_deg: [95, 185, 275, 5]"))
    assert not m.is_paper_layout and m.cable_angles == PAPER_CABLE_ANGLES
    assert np.allclose(m.platform_anchors()[:, 3], 0.05 * np.array([math.cos(math.radians(5)),
                                                                    math.sin(math.radians(5)), 0]))
    assert m.as_dict()["geometry"]["platform_angles_deg"] == [95, 185, 275, 5]


def test_rod_nodes__default_range_and_as_dict(write_config):
    m = load_config(write_config(append="rod:\n  nodes: 80\n"))
    assert m.rod_nodes == 80 and m.as_dict()["rod"] == {"nodes": 80}
    assert "rod.nodes = 401: expected an integer in [4, 400]" in refused(write_config(append="rod:\n  nodes: 401\n"))
    assert load_config(write_config(append="rod:\n  nodes: 40\n")).digest == GAO2012_DIGEST


def test_cable_stiffness__positive_or_null(write_config):
    m = load_config(write_config(append="cables:\n  stiffness: 2.0e+4\n"))
    assert m.cable_stiffness == 2e4 and m.as_dict()["cables"] == {"stiffness": 2e4}
    assert load_config(write_config(append="cables:\n  stiffness: null\n")).digest == GAO2012_DIGEST
    assert "cables.stiffness = -1: expected a positive number (N)" in refused(
        write_config(append="cables:\n  stiffness: -1\n"))


def test_torsional_rigidity__formula_and_override(write_config, mech):
    s = mech.spring
    assert s.C0 == pytest.approx(s.youngs_modulus * math.pi * s.wire_diameter ** 4 / 64 * s.pitch
                                 / (2 * math.pi * s.coil_radius), rel=1e-15)
    m = load_config(write_config("  # flexural_rigidity: 0.2321", "  torsional_rigidity: 0.3"))
    assert m.spring.C0 == 0.3 and m.as_dict()["spring"]["torsional_rigidity"] == 0.3
    assert m.spring.beta0 == s.beta0
    assert "spring.torsional_rigidity = 0" in refused(write_config("  # flexural_rigidity: 0.2321",
                                                                   "  torsional_rigidity: 0"))


@pytest.mark.parametrize("config", ["gao2012", "tri120", "hex60"])
def test_as_dict__reloads_to_the_same_mechanism(config):
    m = load_config(ROOT / "configs" / f"{config}.yaml")
    assert mechanism_from_dict(m.as_dict(), m.source) == m


def test_as_dict_with_every_new_key__reloads_to_the_same_mechanism(mech):
    m = mech.replace(cable_angles=tuple(math.radians(d) for d in (90, 210, 330)),
                     platform_angles=tuple(math.radians(d) for d in (100, 220, 340)),
                     base_radii=(0.05, 0.06, 0.07), base_radius=0.06, rod_nodes=12, cable_stiffness=1e5)
    again = mechanism_from_dict(m.as_dict(), m.source)
    assert again == m and again.digest == m.digest != mech.digest


def test_mechanism__hashable_with_tuples_whatever_was_passed(mech):
    m = mech.replace(cable_angles=[0.0, 2.0, 4.0], base_radii=[0.05, 0.06, 0.07])
    assert isinstance(m.cable_angles, tuple) and isinstance(m.base_radii, tuple)
    assert m.platform_angles == mech.platform_angles      # replace keeps the other field as it was
    assert hash(m) == hash(mech.replace(cable_angles=(0.0, 2.0, 4.0), base_radii=(0.05, 0.06, 0.07)))


def test_mechanism_constructed_directly__platform_angles_default_to_cable_angles(mech):
    fields = {f: getattr(mech, f) for f in ("name", "gravity", "spring", "base_radius", "platform_radius", "payload",
                                            "t0", "theta_p_max", "limits", "base_radius_bounds",
                                            "platform_radius_bounds")}
    m = Mechanism(**fields, cable_angles=(0.0, 2.0, 4.0))
    assert m.platform_angles == (0.0, 2.0, 4.0) and m.n_cables == 3
    assert Mechanism(**fields).is_paper_layout


def test_prototype_file__is_the_paper_layout():
    assert load_config(PROTOTYPE).is_paper_layout
