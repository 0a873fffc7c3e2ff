"""Strings from geometry (docs/model.md §13): sections, the chain, damping, steady twist,
modes against the closed form and the continuum, the config form and its bad input."""
import math
from pathlib import Path

import numpy as np
import pytest

from stickslip.models.modes import (
    continuum_frequencies, modes, natural_frequencies, uniform_tip_frequencies)
from stickslip.models.parameters import DrillString, Parameters
from stickslip.models.strings import (
    DEFAULT_ELEMENTS, INCH, MAX_ELEMENTS, Chain, Damping, GeometryString, Section)
from stickslip.validation import ConfigError, InputError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def dp(**kw):
    return Section(5000.0, 5 * INCH, 4.276 * INCH, name="dp", **kw)


def bha(**kw):
    return Section(200.0, 6.5 * INCH, (2 + 13 / 16) * INCH, name="bha", **kw)


def well(h=50.0, rigid=True, **kw):
    return GeometryString((dp(), bha(rigid=rigid)), top_drive_inertia=2900.0,
                          max_element_length=h, **kw)


# --- sections and the chain --------------------------------------------------------------

def test_section_formulas_by_hand():
    s = dp()
    assert s.od == 0.127 and s.id == pytest.approx(0.1086104, abs=1e-16)  # inches exact
    j = math.pi / 32 * (0.127 ** 4 - 0.1086104 ** 4)
    assert s.polar_moment == pytest.approx(j, rel=1e-14)
    assert s.inertia == pytest.approx(7850 * j * 5000, rel=1e-14)
    assert s.torsional_rigidity == pytest.approx(79.3e9 * j, rel=1e-14)
    assert s.wave_speed == pytest.approx(math.sqrt(79.3e9 / 7850), rel=1e-15)   # 3178.35 m/s
    assert s.impedance == pytest.approx(j * math.sqrt(79.3e9 * 7850), rel=1e-14)  # 296.37
    t = dp(tool_joint_factor=1.05)  # joints add inertia, not stiffness
    assert t.inertia == pytest.approx(1.05 * s.inertia, rel=1e-15)
    assert t.torsional_rigidity == s.torsional_rigidity
    assert t.wave_speed == pytest.approx(s.wave_speed / math.sqrt(1.05), rel=1e-15)


def test_chain_nodes_split_each_element_half_and_half():
    s = GeometryString((dp(), bha()), top_drive_inertia=2900.0, bit_inertia=7.0,
                       max_element_length=300.0)
    c = s.chain()
    assert s.element_counts() == [17, 1] and c.elements == 18  # ceil(5000/300), ceil(200/300)
    h = 5000.0 / 17
    ie = dp().effective_density * dp().polar_moment * h
    assert c.inertia[0] == pytest.approx(2900.0 + ie / 2, rel=1e-14)
    assert c.inertia[5] == pytest.approx(ie, rel=1e-14)
    assert c.inertia[17] == pytest.approx(ie / 2 + bha().inertia / 2, rel=1e-14)
    assert c.inertia[18] == pytest.approx(bha().inertia / 2 + 7.0, rel=1e-14)
    assert c.inertia.sum() == pytest.approx(2900 + 7 + dp().inertia + bha().inertia, rel=1e-14)
    assert c.stiffness[0] == pytest.approx(dp().torsional_rigidity / h, rel=1e-14)
    assert c.stiffness[-1] == pytest.approx(bha().torsional_rigidity / 200.0, rel=1e-14)
    assert c.depth[-1] == pytest.approx(5200.0, rel=1e-14)
    # exact multiples do not gain an element from rounding
    assert well(50.0, rigid=False).element_counts() == [100, 4]


def test_rigid_bha_is_lumped_on_the_bottom_node():
    c = well(50.0).chain()
    assert c.elements == 100
    assert c.inertia[-1] == pytest.approx(dp().inertia / 200 + bha().inertia, rel=1e-14)
    with pytest.raises(InputError, match="only the bottom sections can be rigid"):
        GeometryString((bha(rigid=True), dp()), top_drive_inertia=1.0)


def test_matrices_tridiagonal_and_the_lumped_string_is_the_one_element_chain():
    s = GeometryString((dp(),), top_drive_inertia=10.0, max_element_length=1000.0,
                       damping=Damping("rayleigh", (0.3, 0.02)))
    c = s.chain()
    m, k, cc = c.matrices()
    assert np.allclose(k @ np.ones(6), 0.0, atol=1e-6 * k.max())  # a rigid rotation: no torque
    assert np.count_nonzero(np.triu(k, 2)) == 0 and np.allclose(k, k.T)
    assert np.allclose(cc, 0.3 * m + 0.02 * k, rtol=1e-14, atol=0)
    d = DrillString()
    m, k, cc = Chain.from_lumped(d).matrices()
    # §2: I0 th0'' + k (th0 − thb) + c (th0' − thb') = T_top, I thb'' + ... = T_bit
    np.testing.assert_array_equal(m, np.diag([d.inertia_top, d.inertia_bit]))
    np.testing.assert_array_equal(k, d.stiffness * np.array([[1, -1], [-1, 1]]))
    np.testing.assert_array_equal(cc, d.damping * np.array([[1, -1], [-1, 1]]))
    r = modes(Chain.from_lumped(d))
    assert r.omega[0] == pytest.approx(0.85, rel=1e-14)
    assert r.damping_ratios[0] == pytest.approx(0.25, rel=1e-14)
    assert Parameters().chain().elements == 1


def test_modal_ratio_gives_the_first_mode_exactly_and_grows_with_frequency():
    s = well(100.0, rigid=False, damping=Damping("modal_ratio", 0.05))
    c = s.chain()
    assert np.all(c.absolute_damping == 0)
    r = modes(c, "fixed", 5)
    np.testing.assert_allclose(r.damping_ratios, 0.05 * r.omega / r.omega[0], rtol=1e-10)
    # N = 1 with modal_ratio reproduces the study's c = 2 xi wn I on the element
    one = GeometryString((dp(),), top_drive_inertia=1.0, bit_inertia=383.0, max_element_length=1e4,
                         damping=Damping("modal_ratio", 0.25)).chain()
    wn = math.sqrt(one.stiffness[0] / one.inertia[1])
    assert one.damping[0] == pytest.approx(2 * 0.25 * wn * one.inertia[1], rel=1e-13)


def test_rayleigh_and_viscous_per_metre():
    s = well(100.0, rigid=False, damping=Damping("rayleigh", (0.05, 0.005)))
    r = modes(s.chain(), "fixed", 5)
    np.testing.assert_allclose(r.damping_ratios, 0.05 / (2 * r.omega) + 0.005 * r.omega / 2,
                               rtol=1e-10)
    c = well(100.0, rigid=False, damping=Damping("viscous_per_metre", 0.2)).chain()
    assert np.all(c.damping == 0)
    assert c.absolute_damping.sum() == pytest.approx(0.2 * 5200.0, rel=1e-14)
    assert c.absolute_damping[0] == pytest.approx(0.2 * 50.0, rel=1e-14)  # half an element


def test_steady_twist_balances_every_free_node():
    c = well(400.0, rigid=False, damping=Damping("viscous_per_metre", 0.3)).chain()
    w, tau = 10.0, 7000.0
    twist = c.steady_twist(w, tau)
    theta = -np.concatenate([[0.0], np.cumsum(twist)])  # node angles relative to node 0
    _, k, _ = c.matrices()
    # free nodes at steady rotation: −(K θ)_j − d_j w − τ δ_jN = 0
    f = -(k @ theta)[1:] - c.absolute_damping[1:] * w
    f[-1] -= tau
    assert np.abs(f).max() < 1e-9 * tau
    assert c.steady_torque(w, tau)[-1] == pytest.approx(tau + c.absolute_damping[-1] * w)
    d = DrillString()
    assert Chain.from_lumped(d).steady_twist(5.0, 3000.0)[0] == pytest.approx(3000 / d.stiffness)


# --- modes against the closed form and the continuum -------------------------------------

def closed_form(s, count=5):
    tip = s.bit_inertia + sum(x.inertia for x in s.sections if x.rigid)
    p = s.sections[0]
    return uniform_tip_frequencies(p.inertia, tip, p.length, p.wave_speed, count)


def test_closed_form_root_satisfies_the_equation():
    s = well()
    w = closed_form(s)
    x = w * 5000.0 / dp().wave_speed
    np.testing.assert_allclose(x * np.tan(x), dp().inertia / bha().inertia, rtol=1e-11)
    np.testing.assert_allclose(continuum_frequencies(s, "fixed", 5), w, rtol=1e-13)


def test_lumped_frequencies_converge_to_the_closed_form_at_second_order():
    errors = [np.abs(natural_frequencies(well(h).chain(), "fixed", 5) / closed_form(well(h)) - 1)
              for h in (100.0, 50.0, 25.0)]
    orders = np.log2(errors[0] / errors[1]), np.log2(errors[1] / errors[2])
    # measured: 1.995..2.000 (100 -> 50 m), 1.999..2.000 (50 -> 25 m)
    for o in orders:
        assert np.all(np.abs(o - 2.0) < 0.01), o
    assert errors[1].max() < 1e-3  # measured 7.2e-4 at 50 m (mode 5)
    assert errors[1].max() > 5e-4  # ... and not a frozen number


def test_stepped_string_and_free_top_converge_to_the_continuum():
    for top in ("fixed", "free"):
        s = lambda h: well(h, rigid=False)  # noqa: E731
        ref = continuum_frequencies(s(50.0), top, 5)
        e = [np.abs(natural_frequencies(s(h).chain(), top, 5) / ref - 1) for h in (100, 50, 25)]
        for a, b in zip(e, e[1:]):
            assert np.all(np.abs(np.log2(a / b) - 2.0) < 0.02), (top, np.log2(a / b))


def test_free_top_leaves_out_the_rigid_body_mode():
    s = well(100.0, rigid=False)
    r = modes(s.chain(), "free", 3)
    assert r.omega[0] > 0.5  # the first flexible mode (0.87 rad/s), not ~0
    heavy = GeometryString(s.sections, top_drive_inertia=1e12, max_element_length=100.0)
    np.testing.assert_allclose(natural_frequencies(heavy.chain(), "free", 3),
                               natural_frequencies(heavy.chain(), "fixed", 3), rtol=1e-6)
    assert r.shapes.shape == (s.element_count + 1, 3)
    assert np.all(np.abs(r.shapes).max(axis=0) == 1.0)


def test_default_discretisation_meets_the_accuracy_target_on_every_example():
    for f in EXAMPLES.glob("*.toml"):
        s = Parameters.from_toml(f).string
        if not isinstance(s, GeometryString):
            continue
        w = natural_frequencies(s.chain(), "fixed", 5)
        assert np.abs(w / continuum_frequencies(s, "fixed", 5) - 1).max() < 1e-3, f.name
    short = Parameters.from_toml(EXAMPLES / "short_well_2km.toml").string
    assert short.max_element_length is None and short.element_count == DEFAULT_ELEMENTS


# --- the config form ---------------------------------------------------------------------

def test_examples_load():
    assert Parameters.from_toml(EXAMPLES / "study.toml") == Parameters()
    land = Parameters.from_toml(EXAMPLES / "land_well_5km.toml")
    s = land.string
    assert s.sections[0].od == 0.127 and s.sections[1].od == 6.5 * 0.0254
    assert s.sections[1].id == pytest.approx(0.0714375, abs=1e-17)
    assert s.element_count == 104 and s.damping == Damping("modal_ratio", 0.05)
    assert Parameters.from_dict(land.to_dict()) == land


GOOD = """
[string]
top_drive_inertia = 2900.0
max_element_length = 50.0
[[string.section]]
length = 5000.0
od = 0.127
id = 0.10861
[[string.section]]
length = 200.0
od = 0.1651
id = 0.0714375
"""


def load(text, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(text)
    return Parameters.from_toml(f)


@pytest.mark.parametrize("old,new,message", [
    ("length = 200.0", "length = -1.0", "string.section[2].length must be > 0 m"),
    ("od = 0.1651", "od = 0.0", "string.section[2].od must be > 0 m"),
    ("id = 0.0714375", "id = 0.2", "string.section[2].id must be < string.section[2].od"),
    ("id = 0.0714375", 'id = 0.07\nmaterial = "unobtainium"', "string.section[2].material must be one of steel"),
    ("od = 0.1651", 'od = 6.5', "string.section[2].od = 6.5 m is larger than any pipe"),
    ("id = 0.0714375", 'id = 2.8\ndiameter_unit = "mm"', "string.section[2].diameter_unit must be one of m, in"),
    ("id = 0.0714375", 'id = 0.07\nmaterial = "steel"\ndensity = 7800.0', "give string.section[2].material or"),
    ("id = 0.0714375", 'id = 0.07\nshear_modulus = 80e9', "string.section[2].shear_modulus needs string.section[2].density"),
    ("id = 0.0714375", 'id = 0.07\ntool_joint_factor = 0.9', "tool_joint_factor must be >= 1"),
    ("id = 0.0714375", 'id = 0.07\nelements = 0', "string.section[2].elements must be an integer >= 1"),
    ("id = 0.0714375", 'id = 0.07\nlen = 3', "unknown key 'len' in [string.section[2]]"),
    ("length = 200.0\n", "", "string.section[2].length is required"),
    ("max_element_length = 50.0", "max_element_length = 0.0052", "would have 1000001 elements; its modal analysis would need 3.2e+04 GB"),
    ("top_drive_inertia = 2900.0", "inertia_bit = 1.0", "unknown key 'inertia_bit' in [string]"),
    ("top_drive_inertia = 2900.0", "bit_inertia = 1.0", "string.top_drive_inertia is required"),
    ("max_element_length = 50.0", "max_element_length = 50.0\ndamping = {modal_ratio = 0.1, rayleigh = [0.1, 0.2]}", "needs exactly one of"),
    ("max_element_length = 50.0", "max_element_length = 50.0\ndamping = {rayleigh = [0.1]}", "string.damping.rayleigh must be [alpha"),
    ("max_element_length = 50.0", "max_element_length = 50.0\ndamping = {modal_ratio = -0.1}", "string.damping.modal_ratio must be >= 0"),
    ("max_element_length = 50.0", "max_element_length = 50.0\ndamping = {viscous = 1.0}", "unknown key 'viscous' in [string.damping]"),
    ("od = 0.1651", 'od = "6.5 in"', "string.section[2].od must be a finite number"),
])
def test_bad_geometry_names_the_key(tmp_path, old, new, message):
    assert old in GOOD
    load(GOOD, tmp_path)  # the unmodified file loads
    with pytest.raises(ConfigError) as e:
        load(GOOD.replace(old, new, 1), tmp_path)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_geometry_keys_without_sections_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="string.top_drive_inertia belongs to a string from geometry"):
        load("[string]\ntop_drive_inertia = 1.0\ninertia_bit = 3.0\n", tmp_path)
    with pytest.raises(ConfigError, match="string.section must be one or more"):
        load("[string]\ntop_drive_inertia = 1.0\nsection = 3\n", tmp_path)


def test_a_million_elements_is_refused_before_anything_is_built():
    with pytest.raises(InputError, match=f"at most {MAX_ELEMENTS} elements"):
        GeometryString((Section(1e6, 0.1, 0.05),), top_drive_inertia=1.0, max_element_length=1.0)


def test_the_lumped_only_api_refuses_a_geometry_string(tmp_path):
    """Simulation takes a string from geometry (the N-node engine); what still reads the
    lumped fields refuses with one line."""
    p = load(GOOD, tmp_path)
    with pytest.raises(InputError, match="string from geometry"):
        p.require_lumped()
    with pytest.raises(InputError, match="string from geometry"):
        p.with_string(inertia_top=3.0)


# --- `stickslip modes` -------------------------------------------------------------------

def test_modes_cli_json_matches_the_api(tmp_path, capsys):
    import json

    from stickslip import cli
    cfg = EXAMPLES / "land_well_5km.toml"
    png = tmp_path / "m.png"
    assert cli.main(["modes", "--config", str(cfg), "--json", "--count", "3", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    s = Parameters.from_toml(cfg).string
    w = natural_frequencies(s.chain(), "fixed", 3)
    assert d["top"] == "fixed" and d["elements"] == 104
    np.testing.assert_allclose(d["frequencies_hz"], w / (2 * np.pi), rtol=1e-12)
    assert d["frequencies_hz"][0] == pytest.approx(0.12916, abs=5e-6)
    assert [x["impedance"] for x in d["sections"]] == [x.impedance for x in s.sections]
    assert d["sections"][0]["wave_speed"] == pytest.approx(3178.35, abs=0.01)
    assert len(d["mode_shapes"]) == 3 and len(d["mode_shapes"][0]) == 105
    assert d["mode_shapes"][0][0] == 0.0  # the held top
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["modes", "--config", str(cfg), "--top", "free", "--json"]) == 0
    free = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(free["frequencies_hz"],
                               natural_frequencies(s.chain(), "free", 5) / (2 * np.pi), rtol=1e-12)


def test_modes_cli_on_the_lumped_study(capsys):
    from stickslip import cli
    assert cli.main(["modes"]) == 0
    out = capsys.readouterr().out
    assert "1 element;" in out and "0.13528" in out  # 0.85 rad/s
