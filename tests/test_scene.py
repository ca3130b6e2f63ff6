"""Scenes: TOML files and dataclasses, validation messages, assembly, protocols and the CLI.

Units: lengths in D, forces in k_b·D (soft) or γD (MW).
"""

import glob
import os

import numpy as np
import pytest
from ase.io import read

from ase_bubbles.caps import cell_axis
from ase_bubbles.cli import main
from ase_bubbles.gravity import Gravity
from ase_bubbles.pins import GluedBubbles
from ase_bubbles.scene import (BubblesSpec, CapSpec, CapsSpec, ConfinementSpec, GravitySpec, OutputsSpec, PinSpec,
                               ProtocolSpec, Scene, SceneError, load_scene, run_scene)
from ase_bubbles.storage import read_sweep
from ase_bubbles.trap import RadialConfinement

EXAMPLES = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "examples", "scenes", "*.toml")))

SMALL = """
name = "small"
[bubbles]
n = 5
model = "soft"
[bubbles.parameters]
k_w = 2.0
[confinement]
trap = 0.4
[caps]
length = 4.8
[caps.bottom]
kind = "slanted"
angle = 10.0
azimuth = 45.0
[gravity]
g = 0.01
[[pins]]
index = -1
position = [0.1, 0.0, 4.3]
anchor = "top"
[protocol]
kind = "compress"
to = 4.6
step = 0.1
"""


def small_object():
    return Scene(name="small",
                 bubbles=BubblesSpec(n=5, model="soft", parameters={"k_w": 2.0}),
                 confinement=ConfinementSpec(trap=0.4),
                 caps=CapsSpec(length=4.8, bottom=CapSpec("slanted", angle=10.0, azimuth=45.0)),
                 gravity=GravitySpec(g=0.01),
                 pins=[PinSpec(index=-1, position=[0.1, 0.0, 4.3], anchor="top")],
                 protocol=ProtocolSpec(kind="compress", to=4.6, step=0.1))


def test_file_and_object_are_the_same_scene_and_give_the_same_result(tmp_path):
    from_file, from_object = Scene.from_toml(SMALL), small_object()
    assert from_file == from_object
    a, b = run_scene(from_file)[0], run_scene(from_object)[0]
    np.testing.assert_array_equal(a.result.positions, b.result.positions)
    np.testing.assert_array_equal(a.result.energy, b.result.energy)
    assert a.result.converged.all() and len(a.result.length) == 3


def test_build_assembles_only_the_effects_asked_for():
    atoms = small_object().build()
    kinds = [type(c) for c in atoms.constraints]
    assert kinds == [RadialConfinement, Gravity, GluedBubbles]
    assert atoms.calc.parameters["caps"] == {"bottom": {"angle": 10.0, "azimuth": 45.0}, "top": "flat"}
    assert atoms.calc.parameters["cylinder_diameter"] is None
    np.testing.assert_allclose(atoms.positions[4], [*(cell_axis(atoms) + [0.1, 0.0]), 4.3])
    bare = Scene(bubbles=BubblesSpec(n=3)).build()
    assert bare.constraints == [] and bare.calc.parameters["caps"] is None


@pytest.mark.parametrize("path", EXAMPLES, ids=os.path.basename)
def test_example_scenes_load_and_round_trip_through_toml(path):
    scene = load_scene(path)
    assert Scene.from_toml(scene.to_toml()) == scene
    assert Scene.from_dict(scene.to_dict()) == scene
    scene.build(scene.bubbles.sizes()[0])


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_zero_strength_effects_change_nothing(model):
    # g = 0, caps 'slanted' at angle 0 (the general plane path), a cylinder too wide to touch
    base = Scene(bubbles=BubblesSpec(n=6, model=model, perturbation=1e-2, seed=3),
                 confinement=ConfinementSpec(trap=0.4), caps=CapsSpec(length=5.6),
                 protocol=ProtocolSpec(kind="compress", to=5.4, step=0.1))
    zero = Scene(bubbles=base.bubbles, confinement=ConfinementSpec(trap=0.4, cylinder_diameter=50.0),
                 caps=CapsSpec(length=5.6, bottom=CapSpec("slanted", angle=0.0, azimuth=30.0),
                               top=CapSpec("slanted", angle=0.0, azimuth=-70.0)),
                 gravity=GravitySpec(g=0.0), protocol=base.protocol)
    a, b = base.build(), zero.build()
    assert len(b.constraints) == 2 and "wall_force" not in a.calc.results
    assert b.get_potential_energy() == pytest.approx(a.get_potential_energy(), rel=1e-13)
    np.testing.assert_allclose(b.get_forces(), a.get_forces(), atol=1e-13)
    np.testing.assert_allclose(b.calc.results["cap_forces"], a.calc.results["cap_forces"], rtol=1e-13)
    ra, rb = run_scene(base)[0].result, run_scene(zero)[0].result
    np.testing.assert_allclose(rb.positions, ra.positions, atol=1e-9)
    np.testing.assert_allclose(rb.cap_force, ra.cap_force, rtol=1e-8)


def test_glued_bubbles_stay_on_their_caps_through_a_compression():
    scene = Scene(bubbles=BubblesSpec(n=6), confinement=ConfinementSpec(trap=0.3),
                  pins=[PinSpec(0, [0.12, 0.0, 0.5]), PinSpec(5, [0.0, 0.12, 5.5], anchor="top")],
                  protocol=ProtocolSpec(kind="compress", to=5.5, step=0.1))
    result = run_scene(scene)[0].result
    axis = np.asarray(result.attrs["axis"])
    pos, lengths = result.positions, result.length
    np.testing.assert_allclose(pos[:, 0], np.tile([*(axis + [0.12, 0.0]), 0.5], (len(lengths), 1)), atol=1e-12)
    np.testing.assert_allclose(pos[:, 5, :2], np.tile(axis + [0.0, 0.12], (len(lengths), 1)), atol=1e-12)
    np.testing.assert_allclose(lengths - pos[:, 5, 2], 0.5, atol=1e-12)
    # touching the caps exactly, the glued bubbles take the load instead of the caps
    assert result.converged.all() and np.all(result.cap_force == 0.0)
    assert np.linalg.norm(pos[-1, 1] - pos[-1, 0]) < 0.999 and np.linalg.norm(pos[-1, 4] - pos[-1, 5]) < 0.999


def test_cycle_writes_both_legs_and_returns_to_the_start(tmp_path):
    scene = Scene(name="cyc", bubbles=BubblesSpec(n=4), confinement=ConfinementSpec(trap=0.4),
                  protocol=ProtocolSpec(kind="cycle", to=3.8, step=0.1),
                  outputs=OutputsSpec(h5="{name}_n{n}.h5"))
    runs = run_scene(scene, outdir=str(tmp_path))
    assert [r.leg for r in runs] == ["compress", "expand"]
    assert runs[1].result.length[0] == pytest.approx(3.8) and runs[1].result.length[-1] == pytest.approx(4.0)
    data, attrs = read_sweep(tmp_path / "cyc_n4-expand.h5")
    assert attrs["scene"]["protocol"]["kind"] == "cycle" and attrs["scene_leg"] == "expand"
    assert (tmp_path / "cyc_n4-compress.h5").exists()


def test_several_sizes_run_once_each_and_relax_beyond_the_chain_length(tmp_path):
    # L = 4.5 exceeds the length of 3 and 4 bubbles: relax still works (no sweep there)
    scene = Scene(name="sizes", bubbles=BubblesSpec(n=[3, 4, 5]), confinement=ConfinementSpec(trap=0.2),
                  caps=CapsSpec(length=4.5), outputs=OutputsSpec(h5="{name}_{n}.h5", traj="{name}_{n}.traj"))
    runs = run_scene(scene, outdir=str(tmp_path))
    assert [r.n for r in runs] == [3, 4, 5] and all(r.result.converged.all() for r in runs)
    for r in runs:
        frame = read(tmp_path / f"sizes_{r.n}.traj")
        assert len(frame) == r.n and frame.info["L"] == pytest.approx(4.5)
        data, attrs = read_sweep(tmp_path / f"sizes_{r.n}.h5")
        assert data["positions"].shape == (1, r.n, 3) and attrs["scene"]["name"] == "sizes"
    assert runs[2].result.cap_force[0].min() > 0 and runs[0].result.cap_force[0].max() == 0.0


BAD = [
    ('[bubbles]\nn = 5\nmodle = "mw"\n', "unknown field bubbles.modle", 3),
    ('[bubbles]\nn = 5\n[caps.top]\nkind = "slanted"\nangle = 95\n', "caps.top.angle", 5),
    ('[bubbles]\nn = 5\n[caps]\ntop = {kind = "slanted", angle = -3}\n', "caps.top.angle", 4),
    ('[bubbles]\nn = 5\n[caps.bottom]\nkind = "flat"\nangle = 5\n', "caps.bottom.angle is only for", 5),
    ('[bubbles]\nn = 5\n[protocol]\nkind = "compress"\n', "protocol.to is required", 3),
    ('[bubbles]\nn = 5\n[caps]\nlength = 4.0\n[protocol]\nkind = "compress"\nto = 4.5\n',
     "protocol.to = 4.5 must lie below the initial L = 4", 7),
    ('[bubbles]\nn = 5\n[protocol]\nkind = "compress"\nto = 6\n', "must not exceed the sum of the diameters", 5),
    ('[bubbles]\nn = 5\n[caps.top]\nkind = "none"\n[protocol]\nkind = "compress"\nto = 4\n',
     "caps.top.kind must not be 'none'", 6),
    ('[bubbles]\nn = [5, 6]\n[outputs]\nh5 = "x.h5"\n', "outputs.h5 must contain {n}", 4),
    ('[bubbles]\nn = 5\n[[pins]]\nindex = 0\n[[pins]]\nindex = 9\n', "pins[1].index must lie in [-5, 4]", 6),
    ('[bubbles]\nn = 5\n[bubbles.parameters]\nlaw = "hooke"\nk_b = -1\n', "bubbles.parameters: k_b", 5),
    ('[bubbles]\nn = 5\nmodel = "mw"\n[bubbles.parameters]\nkb = 1\n', "unknown MorseWitten parameter", 5),
    ('[bubbles]\nn = 5\n[bubbles.parameters]\ncaps = "none"\n', "set walls in [caps]", 4),
    ('[bubbles]\nn = 5\n[gravity]\ng = 0.1\ndirection = [0, 0, 2]\n', "gravity.direction must be a unit", 5),
    ('[bubbles]\nn = 5\nmodel = "mw"\ndiameters = [1, 1, 1, 1, 1]\n', "bubbles.diameters", 4),
    # issue 20: a cylinder narrower than a bubble ran six "straight" steps; g = 1e300 never ended
    ('[bubbles]\nn = 6\n[confinement]\ncylinder_diameter = 0.5\n',
     "confinement.cylinder_diameter (D_c in D, wider than the largest bubble) must lie in (1, inf), got 0.5", 4),
    ('[bubbles]\nn = 3\ndiameters = [1, 2, 1]\n[confinement]\ncylinder_diameter = 1.5\n',
     "confinement.cylinder_diameter (D_c in D, wider than the largest bubble) must lie in (2, inf), got 1.5", 5),
    ('[bubbles]\nn = 5\n[gravity]\ng = 1e300\n',
     "gravity.g (force per bubble, k_b*D or gamma*D) must lie in [0, 1], got 1e+300: one unit already overlaps", 4),
    ('[bubbles\nn = 5\n', "1:9: invalid TOML", None),
    ('[confinement]\ntrap = 0.4\n', "bubbles.n is required", None),
]


@pytest.mark.parametrize("text, message, line", BAD)
def test_bad_scene_files_name_the_field_and_line(tmp_path, text, message, line):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert message in str(info.value)
    if line is not None:
        assert str(info.value).startswith(f"{path}:{line}: ")


def test_python_objects_are_validated_with_dotted_paths():
    with pytest.raises(SceneError, match=r"bubbles\.n \(number of bubbles\) must be an integer >= 1"):
        Scene(bubbles=BubblesSpec(n=0))
    with pytest.raises(SceneError, match=r"caps\.bottom\.kind"):
        Scene(bubbles=BubblesSpec(n=3), caps=CapsSpec(bottom=CapSpec("tilted")))
    with pytest.raises(SceneError, match=r"pins: a bubble is glued twice"):
        Scene(bubbles=BubblesSpec(n=3), pins=[PinSpec(0), PinSpec(-3)])
    with pytest.raises(SceneError, match=r"caps must be a CapsSpec"):
        Scene(bubbles=BubblesSpec(n=3), caps={"length": 3})


def test_cli_run_writes_the_outputs_and_bad_files_exit_2(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL + '[outputs]\nh5 = "{name}.h5"\ntraj = "{name}.traj"\nplot = "{name}.png"\n')
    assert main(["run", str(scene), "--outdir", str(tmp_path / "out"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "small N=5 compress: 3 steps (3 converged)" in out
    for name in ("small.h5", "small.traj", "small.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    assert len(read(tmp_path / "out" / "small.traj", ":")) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text('[bubbles]\nn = 5\n[caps.top]\nkind = "slanted"\nangle = 95\n')
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"ase-bubbles: error: {bad}:5: caps.top.angle")
    with pytest.raises(SystemExit) as exit_info:
        main(["run"])
    assert exit_info.value.code == 2


# --- every example scene runs, with assertions on what its header says it shows ------------------

def _first(labels, name):
    """Index of the first recorded step labelled ``name``."""
    return list(labels).index(name)


def _planarity(positions, axis):
    """Second over first singular value of the centres' offsets from the axis (0: one plane)."""
    s = np.linalg.svd(positions[:, :2] - axis, compute_uv=False)
    return s[1] / s[0]


def check_figure3_mw_n10(runs, scene):
    r = runs[0].result
    np.testing.assert_allclose(r.length, 10.0 - 0.05 * np.arange(141), atol=1e-12)  # 10 -> 3 D by 0.05 D
    assert r.converged.all()
    order = [_first(r.structure, s) for s in ("straight", "buckled", "doublet", "zipper", "2-2-0-A", "3-2-1",
                                              "2-2-0-B")]
    assert order == sorted(order) and order[0] == 0  # the paper's Table 1 sequence, in that order


def check_lathe(runs, scene):
    by_n = {run.n: run for run in runs}
    for run in runs:  # compressed from L = N (just touching) to the stopper spacing
        assert run.result.length[0] == pytest.approx(run.n) and run.result.length[-1] == pytest.approx(13.567)
        assert run.result.converged.all()
    final = {n: (run.result.structure[-1], run.result.contacts[-1], run.result.positions[-1],
                 np.asarray(run.result.attrs["axis"])) for n, run in by_n.items()}
    assert final[14][0] == "buckled" and final[14][1].max() == 2
    assert final[15][0] == "doublet" and (final[15][1] == 3).sum() == 4  # four spheres with extra contacts
    label, contacts, positions, axis = final[17]
    assert contacts.max() == 4 and contacts[0] == contacts[-1] == 2  # a zipper stretch between the ends
    for n, (label, contacts, positions, axis) in final.items():
        # planar, as the experiment's zippers up to N = 22: out of plane by no more than the
        # resolution of the relaxation, fmax / (softest stiffness) = 1e-7 / 4e-5 ≈ 2.5e-3 D,
        # far below the ~0.1 D of a twist
        lowest = by_n[n].result.lowest_eigenvalue[-1]
        assert _planarity(positions, axis) < 4 * scene.protocol.fmax / lowest, n
    # the gallery: one row per N, its spheres, named by what the contacts show
    from ase_bubbles.plotting import gallery_figure
    from ase_bubbles.scene import final_states

    states = final_states(runs)
    names = {n: state["name"] for n, state in zip(sorted(by_n), states)}
    assert names[14] == "buckled" and names[15] == "doublet"
    assert names[17] == ("partial zipper" if (final[17][1] >= 4).sum() == 1 else "zipper")
    fig = gallery_figure(states)
    for ax, n in zip(fig.axes, sorted(by_n)):
        circles = [p for p in ax.patches if p.get_gid() == "bubble"]
        assert len(circles) == n and ax.get_title(loc="left") == f"N = {n}"
        assert ax.get_title(loc="right").startswith(names[n])
        # seen across the tube: the circles' centres are the spheres' z and their offsets in one plane
        np.testing.assert_allclose(sorted(c.center[0] for c in circles), sorted(by_n[n].result.positions[-1][:, 2]))
    import matplotlib.pyplot as plt

    plt.close(fig)


def check_foam_column_cylinder(runs, scene):
    r = runs[0].result
    load = r.cap_force.mean(axis=1)
    assert r.converged.all() and r.length[-1] == pytest.approx(4.5)
    # folds at zero load: nothing resists buckling, so the caps carry only the relaxation's residual —
    # the z-balance of the chain bounds it by the sum of the residual forces, N fmax
    assert np.all(np.abs(load[r.length > 5.3]) <= scene.bubbles.n * scene.protocol.fmax)
    assert load[-1] > 1e-3  # jammed against the wall, it carries force
    wall = 0.5 * 1.8 - 0.5  # largest centre distance from the axis inside the D_c = 1.8 D cylinder
    assert r.max_radial[-1] > wall - 0.01  # a bubble at the wall (pressed into it: centre beyond by its indentation)
    jammed = (r.contacts == 3).all(axis=1)  # two neighbours (or a cap) and the wall: a zig-zag against the wall
    jam = r.length[jammed].max()
    assert 5.1 < jam < 5.3 and (load[r.length < jam - 1e-9] > 1e-4).all()  # jams at L ~ 5.2 D, then carries force


def check_gravity_column(runs, scene):
    r = runs[0].result
    n, g = 12, 0.02
    assert r.converged.all()
    np.testing.assert_allclose(r.cap_force[0], [n * g, 0.0], rtol=1e-4, atol=1e-9)  # the bottom cap carries N g
    assert r.positions[0, :, 2].max() < 14.0 - 2.0  # settled well below where the chain started
    atoms = runs[0].atoms
    atoms.calc = scene.build(n).calc
    contact = atoms.calc.get_forces(atoms)  # contact forces alone (gravity is a constraint)
    order = np.argsort(-atoms.positions[:, 2])
    for k in range(1, n + 1):  # the spheres below hold up the k highest: their weight k g, no more
        assert contact[order[:k], 2].sum() == pytest.approx(k * g, abs=1e-5)


def check_glued_ends(runs, scene):
    r = runs[0].result
    axis = np.asarray(r.attrs["axis"])
    bottom, top = r.positions[:, 0], r.positions[:, -1]
    np.testing.assert_allclose(bottom, np.tile([*(axis + [0.15, 0.0]), 0.5], (len(r.length), 1)), atol=1e-12)
    np.testing.assert_allclose(top[:, :2], np.tile(axis + [0.0, 0.15], (len(r.length), 1)), atol=1e-12)
    np.testing.assert_allclose(r.length - top[:, 2], 0.5, atol=1e-12)  # rides on the moving upper cap
    assert r.length[-1] == pytest.approx(5.0) and r.converged.all()
    assert r.max_radial[0] > 0.1  # off-centre from the start: no straight chain to buckle


def check_slanted_caps(runs, scene):
    r = runs[0].result
    axis = np.asarray(r.attrs["axis"])
    x = r.positions[1, [0, -1], 0] - axis[0]  # the first compressed step
    assert x[0] * x[1] < 0 and np.abs(x).min() > 1e-3  # the end bubbles pushed sideways, opposite ways
    assert r.converged.all() and r.length[-1] == pytest.approx(5.0)


def check_cycle_soft(runs, scene):
    compress, expand = (run.result for run in runs)
    assert [run.leg for run in runs] == ["compress", "expand"]
    assert expand.length[-1] == pytest.approx(10.0) and expand.max_radial[-1] < 1e-6  # back on the axis
    assert expand.structure[-2] == "straight"  # (at L = N exactly the contacts are lost: not labelled straight)
    assert compress.converged.all() and expand.converged.all()
    on_the_way_in = dict(zip(np.round(compress.length, 6), compress.structure))
    differ = [L for L, s in zip(np.round(expand.length, 6), expand.structure) if on_the_way_in.get(L, s) != s]
    assert differ  # hysteresis: at some L the two legs hold different structures


def check_spin_soft(runs, scene):
    """Spin-down at L = 4.6 D: straight while k > k_c(L), buckled below (the analytic threshold of
    tests/test_ksweep.py), every step at that L."""
    from test_ksweep import buckling_k

    (run,) = runs
    result = run.result
    assert run.leg == "spin" and result.attrs["sweep_parameter"] == "k"
    assert np.all(result.length == 4.6) and result.k[0] == 1.0 and result.k[-1] == pytest.approx(0.2, abs=1e-12)
    assert result.converged.all()
    k_c = buckling_k(5, 4.6)
    assert all(label == "straight" for k, label in zip(result.k, result.structure) if k > k_c + 1e-3)
    assert all(label == "buckled" for k, label in zip(result.k, result.structure) if k < k_c - 2e-3)


EXAMPLE_CHECKS = {
    "spin_soft": (check_spin_soft, {}),
    "figure3_mw_n10": (check_figure3_mw_n10, {}),
    "lathe": (check_lathe, {"n": [14, 15, 17]}),  # three of the ten sizes (the same protocol)
    "foam_column_cylinder": (check_foam_column_cylinder, {}),
    "gravity_column": (check_gravity_column, {}),
    "glued_ends": (check_glued_ends, {}),
    "slanted_caps": (check_slanted_caps, {}),
    "cycle_soft": (check_cycle_soft, {}),
}


#: Example scenes whose shortened run and check live beside the module they show.
CHECKED_ELSEWHERE = {
    "foam_column_gravity": "tests/test_local_structure.py::test_foam_column_scene_is_more_compact_at_the_bottom",
}


def test_every_example_scene_has_a_run_check():
    here = os.path.dirname(__file__)
    for name, test in CHECKED_ELSEWHERE.items():
        path, function = test.split("::")
        assert f"def {function}(" in open(os.path.join(here, "..", path)).read(), test
    assert sorted([*EXAMPLE_CHECKS, *CHECKED_ELSEWHERE]) == sorted(os.path.basename(p)[:-5] for p in EXAMPLES)


@pytest.mark.parametrize("name", sorted(EXAMPLE_CHECKS))
def test_example_scene_runs_and_shows_what_it_says(name, tmp_path):
    import warnings

    check, shorten = EXAMPLE_CHECKS[name]
    scene = load_scene(os.path.join(os.path.dirname(__file__), "..", "examples", "scenes", f"{name}.toml"))
    if "n" in shorten:
        scene.bubbles.n = shorten["n"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the model-validity warning of the MW scenes is expected
        runs = run_scene(scene, outdir=str(tmp_path))
    check(runs, scene)
    for run in runs:
        assert all(os.path.exists(f) for f in run.files)
    if scene.outputs.gallery:
        from ase_bubbles.scene import gallery_path

        assert open(gallery_path(scene, str(tmp_path)), "rb").read(4) == b"\x89PNG"


def test_scene_outputs_checked_before_any_work(tmp_path):
    calls = []
    clash = Scene(name="c", bubbles=BubblesSpec(n=4), confinement=ConfinementSpec(trap=0.4),
                  protocol=ProtocolSpec(kind="compress", to=3.8, step=0.1),
                  outputs=OutputsSpec(h5="{name}.h5", traj="{name}.h5"))
    with pytest.raises(ValueError, match="outputs.h5 .* and outputs.traj .* name the same file"):
        run_scene(clash, outdir=str(tmp_path))
    plain = Scene(name="p", bubbles=BubblesSpec(n=4), confinement=ConfinementSpec(trap=0.4),
                  protocol=ProtocolSpec(kind="compress", to=3.8, step=0.1),
                  outputs=OutputsSpec(h5="{name}.h5", plot="{name}.xyz"))
    with pytest.raises(ValueError, match="outputs.plot .* a picture needs"):
        run_scene(plain, outdir=str(tmp_path))
    plain.outputs.plot = None
    run_scene(plain, outdir=str(tmp_path))
    before = (tmp_path / "p.h5").read_bytes()
    original = Scene.build

    def counting(self, n=None):
        calls.append(n)
        return original(self, n)

    Scene.build = counting
    try:
        with pytest.raises(ValueError, match="exists.*--overwrite"):
            run_scene(plain, outdir=str(tmp_path))
    finally:
        Scene.build = original
    assert not calls and (tmp_path / "p.h5").read_bytes() == before
    assert main(["run", _write(tmp_path, plain), "--outdir", str(tmp_path), "--no-progress"]) == 2
    assert main(["run", _write(tmp_path, plain), "--outdir", str(tmp_path), "--no-progress", "--overwrite"]) == 0


def _write(tmp_path, scene):
    path = tmp_path / f"{scene.name}.toml"
    path.write_text(scene.to_toml())
    return str(path)


def test_scene_at_a_model_limit_is_one_line_exit_2(tmp_path, capsys):
    scene = Scene(name="limit", bubbles=BubblesSpec(n=3, model="mw"), confinement=ConfinementSpec(trap=5.0),
                  protocol=ProtocolSpec(kind="compress", to=1.2, step=0.1), outputs=OutputsSpec(h5="{name}.h5"))
    assert main(["run", _write(tmp_path, scene), "--outdir", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ase-bubbles: error:") and "Morse-Witten" in err[-1]
    data, attrs = read_sweep(tmp_path / "limit.h5")
    assert not attrs["complete"] and len(data["length"]) > 0


def test_an_outdir_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL + '[outputs]\nh5 = "{name}.h5"\n')
    assert main(["run", str(scene), "--outdir", str(notes), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ase-bubbles: error: --outdir {notes} is a file, not a folder"], err
    with pytest.raises(ValueError, match=r"^outdir .*notes.txt is a file, not a folder$"):
        run_scene(load_scene(scene), outdir=str(notes))



def test_a_scene_file_with_no_outputs_is_run_with_a_warning_that_it_writes_nothing(tmp_path, capsys):
    bare = Scene(name="b", bubbles=BubblesSpec(n=3), confinement=ConfinementSpec(trap=0.4),
                 protocol=ProtocolSpec(kind="compress", to=2.9, step=0.05))
    path = _write(tmp_path, bare)
    assert main(["run", path, "--outdir", str(tmp_path / "out"), "--no-progress"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: {path} has no [outputs]: the scene runs and writes nothing (add e.g. [outputs] "
                   'h5 = "{name}.h5"; docs/scenes.md)']
    assert os.listdir(tmp_path / "out") == []
    bare.outputs = OutputsSpec(h5="{name}.h5")                # a scene that writes something: no warning
    assert main(["run", _write(tmp_path, bare), "--outdir", str(tmp_path / "out"), "--no-progress"]) == 0
    assert "warning" not in capsys.readouterr().err and os.listdir(tmp_path / "out") == ["b.h5"]
