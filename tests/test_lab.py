"""Experiment units against hand calculations (SI arithmetic written out here, not the module's)."""

import math

import pytest

from ase_bubbles import lab

# The paper's lathe experiment: polypropylene beads D = 3.0 mm, 0.900 g/cm³, in water (0.998 g/cm³
# at 20 °C), 1800 rpm, stoppers 40.7 mm apart.  By hand: ω = 1800 × 2π/60 = 188.50 rad/s,
# ω² = 35 530.6 s⁻², V = π (3e-3 m)³/6 = 1.41372e-8 m³, Δρ = 98 kg/m³,
# k = 98 × 1.41372e-8 × 35 530.6 = 4.9226e-2 N/m;  L/D = 40.7/3 = 13.567.
LATHE = dict(rpm=1800, liquid_density=0.998, particle_density=0.900, diameter=3.0)
LATHE_K = 4.9226e-2

# Air bubbles (1.2e-3 g/cm³) of D = 3 mm in a surfactant solution (0.998 g/cm³, γ = 35 mN/m) at
# 300 rpm: ω² = (10π)² = 986.96 s⁻², Δρ = 996.8 kg/m³, k = 996.8 × 1.41372e-8 × 986.96 = 1.39081e-2 N/m,
# k/γ = 1.39081e-2 / 0.035 = 0.39737 — the paper's k/γ = 0.4 is a slowly spun tube.
BUBBLES = dict(rpm=300, liquid_density=0.998, particle_density=0.0012, diameter=3.0)
BUBBLES_K, BUBBLES_RATIO = 1.39081e-2, 0.39737


def test_lathe_experiment_trap_constant_and_length():
    assert lab.trap_constant(**LATHE) == pytest.approx(LATHE_K, rel=1e-4)
    assert lab.length_in_diameters(40.7, diameter=3.0) == pytest.approx(13.5667, rel=1e-4)


def test_lathe_beads_with_a_stiffness_give_k_over_kb():
    # a Hookean bead stiffness of 10 N/m (an input: the paper's beads are hard, k/k_b -> 0)
    assert lab.trap_ratio("soft", **LATHE, stiffness=10.0) == pytest.approx(LATHE_K / 10.0, rel=1e-4)
    assert lab.force_unit("soft", diameter=3.0, stiffness=10.0) == pytest.approx(10.0 * 3e-3)


def test_bubble_example_k_over_gamma():
    assert lab.trap_constant(**BUBBLES) == pytest.approx(BUBBLES_K, rel=1e-4)
    assert lab.trap_ratio("mw", **BUBBLES, surface_tension=35.0) == pytest.approx(BUBBLES_RATIO, rel=1e-4)
    # the same bubbles as soft spheres with the paper's mapping k_b = γ/2: twice the ratio
    assert lab.trap_ratio("soft", **BUBBLES, surface_tension=35.0) == pytest.approx(2 * BUBBLES_RATIO, rel=1e-4)
    # force unit γD = 0.035 N/m × 3e-3 m = 1.05e-4 N
    assert lab.force_unit("mw", diameter=3.0, surface_tension=35.0) == pytest.approx(1.05e-4)


def test_rotation_rate_inverts_trap_ratio():
    setup = {key: value for key, value in BUBBLES.items() if key != "rpm"}
    rpm = lab.rotation_rate("mw", 0.4, **setup, surface_tension=35.0)
    assert rpm == pytest.approx(300 * math.sqrt(0.4 / BUBBLES_RATIO), rel=1e-4)   # k ∝ ω²
    assert lab.trap_ratio("mw", rpm=rpm, **setup, surface_tension=35.0) == pytest.approx(0.4, rel=1e-12)


def test_volume_gives_the_volume_equivalent_diameter():
    v = math.pi * 3.0 ** 3 / 6.0   # mm³ of a 3 mm sphere
    d, volume = lab.particle_size(volume=v)
    assert d == pytest.approx(3e-3, rel=1e-12) and volume == pytest.approx(v * 1e-9, rel=1e-12)
    by_volume = {**LATHE, "diameter": None, "volume": v}
    assert lab.trap_constant(**by_volume) == pytest.approx(lab.trap_constant(**LATHE), rel=1e-12)


@pytest.mark.parametrize("call, match", [
    (lambda: lab.trap_constant(1800, 0.998, 1.05, diameter=3.0), "particle_density .* below liquid_density"),
    (lambda: lab.trap_constant(-1, 0.998, 0.9, diameter=3.0), "rpm"),
    (lambda: lab.trap_constant(1800, 0.998, 0.9, diameter=3.0, volume=14.0), "exactly one of diameter"),
    (lambda: lab.trap_constant(1800, 0.998, 0.9), "exactly one of diameter"),
    (lambda: lab.trap_ratio("mw", **LATHE), "surface_tension"),
    (lambda: lab.trap_ratio("mw", **LATHE, surface_tension=35, stiffness=1), "stiffness"),
    (lambda: lab.trap_ratio("soft", **LATHE), "exactly one of stiffness"),
    (lambda: lab.trap_ratio("hard", **LATHE, stiffness=1), "model"),
    (lambda: lab.length_in_diameters(0.0, diameter=3.0), "length"),
])
def test_bad_input_names_the_parameter(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("change, words", [
    ({"rpm": 1e6}, ["k/γ = 4.42e+06", "[0.001, 1]", "15 to 476 rpm", "rpm 1e+06 given"]),
    ({"diameter": 3000.0}, ["diameter 3000 looks given in µm, not mm", "(3 mm gives k/γ = 0.397)"]),
    ({"surface_tension": 0.035}, ["surface_tension 0.035 looks given in N/m, not mN/m",
                                  "(35 mN/m gives k/γ = 0.397)"]),
    ({"diameter": 0.003}, ["k/γ = 3.97e-10", "hard-sphere limit", "diameter 0.003 looks given in m, not mm"]),
], ids=["rpm", "diameter-in-um", "surface-tension-in-N/m", "diameter-in-m"])
def test_a_ratio_outside_the_papers_range_warns_naming_the_unit_slip(change, words):
    """Issue 20: k/γ 1000× (or 10⁹×) off passed without a word; the slip is named only where it is one."""
    inputs = {**BUBBLES, "surface_tension": 35.0, **change}
    with pytest.warns(lab.TrapRatioWarning) as record:
        lab.trap_ratio("mw", **inputs)
    assert len(record) == 1
    text = str(record[0].message)
    assert all(word in text for word in words), text
    if "rpm" in change:
        assert "unit slip" not in text   # 3 mm and 35 mN/m are typical: nothing to blame but the rpm


def test_a_ratio_inside_the_range_does_not_warn(recwarn):
    lab.trap_ratio("mw", **BUBBLES, surface_tension=35.0)
    lab.rotation_rate("mw", 0.4, **{k: v for k, v in BUBBLES.items() if k != "rpm"}, surface_tension=35.0)
    assert not [w for w in recwarn if issubclass(w.category, lab.TrapRatioWarning)]


@pytest.mark.parametrize("call, match", [
    (lambda: lab.trap_ratio("mw", 1e300, 0.998, 0.0012, diameter=3.0, surface_tension=35.0),
     r"rpm \(rotation rate, rpm\) must lie in \[0, 1e\+07\], got 1e\+300"),
    (lambda: lab.trap_ratio("mw", 300, 0.998, 0.0012, diameter=1e200, surface_tension=35.0),
     r"diameter \(mm\) must lie in \[1e-06, 10000\]"),
    (lambda: lab.trap_ratio("mw", 300, 0.998, 0.0012, diameter=3.0, surface_tension=1e-300),
     r"surface_tension \(mN/m\) must lie in \[0.001, 10000\]"),
    (lambda: lab.rotation_rate("mw", 1e300, 0.998, 0.0012, diameter=3.0, surface_tension=35.0),
     r"ratio \(k/γ; at most 1e\+07 rpm for these inputs\) must lie in \[0, 4.4\d+e\+08\]"),
    (lambda: lab.length_in_diameters(1e308, diameter=1e-6), r"length \(mm\) must lie in \(0, 1e\+06\]"),
], ids=["rpm", "diameter", "surface-tension", "ratio", "length"])
def test_overflowing_inputs_are_refused_naming_the_parameter_and_range(call, match):
    """Issue 20: `trap_ratio('mw', 1e300, …)` raised OverflowError; every input has a finite range now."""
    with pytest.raises(ValueError, match=match):
        call()
