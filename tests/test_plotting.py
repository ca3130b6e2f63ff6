"""Pictures: physics titles, structure bands cut at the located transitions, integer contact
scale, "not computed" unlike "inhomogeneous" in diagrams, and plotting any file by its kind."""

import concurrent.futures as cf

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402

from ase_bubbles.protocol.diagram import Column, Diagram  # noqa: E402
from ase_bubbles.plotting import (NOT_COMPUTED_COLOUR, STRUCTURE_COLOURS, _column_intervals,  # noqa: E402
                                  diagram_figure, model_title, plot_file, sweep_figure, trap_ratio)
from ase_bubbles.scene import load_scene, run_scene  # noqa: E402
from ase_bubbles.storage import read_sweep  # noqa: E402
from ase_bubbles.protocol.sweep import sweep  # noqa: E402
from ase_bubbles.system import make_system  # noqa: E402


def test_titles_in_physics_notation():
    # sweep files store the trap constant k = ratio × stiffness: 0.8 with γ = 2 is k/γ = 0.4
    mw = {"model": "mw", "n": 10, "k": 0.8, "param_gamma": 2.0}
    assert trap_ratio(mw) == pytest.approx(0.4)
    assert model_title(mw) == "Morse–Witten, N = 10, k/γ = 0.4"
    soft = {"model": "soft", "n": 10, "k": 0.4, "param_k_b": 1.0, "param_law": "hooke"}
    assert model_title(soft) == "Soft spheres (Hookean), N = 10, k/k_b = 0.4"
    assert model_title({**soft, "param_law": "hertz", "k": 0.6, "param_k_b": 2.0}) == \
        "Soft spheres (Hertzian), N = 10, k/k_b = 0.3"
    scene = {**soft, "scene": {"name": "lathe"}, "scene_leg": "compress"}
    assert model_title(scene) == "scene 'lathe' (compress): Soft spheres (Hookean), N = 10, k/k_b = 0.4"
    assert model_title(mw, k=False) == "Morse–Witten, N = 10"


def test_structure_bands_are_cut_at_the_located_transition_in_both_directions():
    compress = {"length": np.array([5.0, 4.9, 4.8, 4.7]), "structure": ["a", "a", "b", "b"],
                "transition_length": np.array([4.83]), "transition_bracket": np.array([[4.84, 4.82]])}
    pieces = _column_intervals(compress)
    assert [p[2] for p in pieces] == ["a", "a", "b", "b"]
    np.testing.assert_allclose([p[:2] for p in pieces], [[5.05, 4.95], [4.95, 4.83], [4.83, 4.75], [4.75, 4.65]])
    expand = {"length": np.array([4.7, 4.8, 4.9, 5.0]), "structure": ["b", "b", "a", "a"],
              "transition_length": np.array([4.83]), "transition_bracket": np.array([[4.84, 4.82]])}
    np.testing.assert_allclose([p[:2] for p in _column_intervals(expand)],
                               [[4.65, 4.75], [4.75, 4.83], [4.83, 4.95], [4.95, 5.05]])
    uneven = {"length": np.array([5.0, 4.8, 4.7]), "structure": ["a", "a", "a"]}  # adaptive steps
    np.testing.assert_allclose([p[:2] for p in _column_intervals(uneven)], [[5.1, 4.9], [4.9, 4.75], [4.75, 4.65]])


@pytest.fixture(scope="module")
def soft_sweep(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("sweep") / "s.h5")
    sweep(make_system("soft", 6, 0.3), to=4.6, step=0.1, h5=path, transition_tol=0.01)
    return path


def test_sweep_figure_shows_structures_transitions_and_integer_contacts(soft_sweep):
    data, attrs = read_sweep(soft_sweep)
    assert len(data["transition_length"]) >= 2  # straight -> buckled -> doublet
    fig = sweep_figure(data, attrs)
    ax_f, ax_s, ax_c = fig.axes[:3]
    assert ax_f.get_title() == "Soft spheres (Hookean), N = 6, k/k_b = 0.3"
    assert "k_b·D" in ax_f.get_ylabel()
    # the colour bar of the contacts has integer ticks 0 .. the largest contact number
    colorbar = ax_c.collections[0].colorbar
    ticks = colorbar.get_ticks()
    np.testing.assert_array_equal(ticks, np.arange(0, data["contacts"].max() + 1))
    # one dashed line per located transition through each panel, at the bisected length
    for ax in (ax_f, ax_s, ax_c):
        lines = [line.get_xdata()[0] for line in ax.get_lines()
                 if line.get_linestyle() in ("--", ":") and len(line.get_xdata())]  # not the legend's
        np.testing.assert_allclose(sorted(lines), sorted(data["transition_length"]))
    # the structure strip is coloured by label, cut at the transitions
    spans = [(p.get_x(), p.get_x() + p.get_width(), p.get_facecolor()[:3]) for p in ax_s.patches]
    assert len(spans) == len(data["length"])  # one band per recorded step
    for at, before, after in zip(data["transition_length"], data["transition_from"], data["transition_to"]):
        above = [colour for low, high, colour in spans if low == pytest.approx(at)]
        below = [colour for low, high, colour in spans if high == pytest.approx(at)]
        assert above == [pytest.approx(to_rgb(STRUCTURE_COLOURS[before]))]
        assert below == [pytest.approx(to_rgb(STRUCTURE_COLOURS[after]))]
    legend = [t.get_text() for t in ax_f.get_legend().get_texts()]
    assert any(text.startswith("straight") for text in legend) and any(t.startswith("buckled") for t in legend)
    plt.close(fig)


def _pixel(fig, ax, x, y):
    fig.canvas.draw()
    px, py = ax.transData.transform((x, y))
    image = np.asarray(fig.canvas.buffer_rgba())
    return image[image.shape[0] - int(round(py)), int(round(px)), :3] / 255.0


def test_diagram_not_computed_looks_unlike_inhomogeneous():
    lengths = np.array([4.0, 3.9, 3.8, 3.7])
    column = {"length": lengths, "structure": np.array(["doublet", "doublet", "inhomogeneous", "inhomogeneous"]),
              "notation": np.array(["", "", "", ""])}
    diag = Diagram({"model": "mw", "n": 4, "ks": [0.1, 0.2, 0.3]}, [Column(0.1, column), Column(0.3, column)])
    fig = diagram_figure(diag, hard_spheres=False)
    ax = fig.axes[0]
    assert ax.get_title() == "Morse–Witten, N = 4 — stability diagram" and ax.get_ylabel() == "k/γ"
    inhomogeneous = _pixel(fig, ax, 3.75, 0.1)
    missing = _pixel(fig, ax, 3.75, 0.2)  # k = 0.2 was requested but never computed
    np.testing.assert_allclose(inhomogeneous, to_rgb(STRUCTURE_COLOURS["inhomogeneous"]), atol=0.02)
    assert np.abs(missing - inhomogeneous).max() > 0.15
    handles = {t.get_text(): h for t, h in zip(ax.get_legend().get_texts(), ax.get_legend().legend_handles)}
    assert handles["not computed"].get_hatch() and "inhomogeneous" in handles
    assert handles["not computed"].get_facecolor()[:3] == pytest.approx(to_rgb(NOT_COMPUTED_COLOUR))
    plt.close(fig)


def test_plot_file_detects_sweep_state_and_diagram(soft_sweep, tmp_path):
    assert plot_file(soft_sweep, str(tmp_path / "s.png")) == "sweep"
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    scene = tmp_path / "relax.toml"
    scene.write_text('name = "at_rest"\n[bubbles]\nn = 4\nmodel = "soft"\n[confinement]\ntrap = 0.4\n'
                     '[caps]\nlength = 3.6\n[protocol]\nkind = "relax"\n[outputs]\nh5 = "{name}.h5"\n')
    run_scene(load_scene(scene), outdir=str(tmp_path))
    assert plot_file(str(tmp_path / "at_rest.h5"), str(tmp_path / "state.png")) == "state"
    assert (tmp_path / "state.png").read_bytes()[:4] == b"\x89PNG"
    from ase_bubbles.protocol.diagram import diagram

    with cf.ThreadPoolExecutor(1) as threads:  # no spawned interpreter to start
        diagram("soft", 4, [0.3], to=3.8, step=0.1, out=str(tmp_path / "d.h5"), executor=threads, optimizer="lbfgs")
    assert plot_file(str(tmp_path / "d.h5"), str(tmp_path / "d.svg")) == "diagram"
    assert b"<svg" in (tmp_path / "d.svg").read_bytes()[:500]
