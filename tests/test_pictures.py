"""Pictures of what was computed: the bifurcation diagram of a branch tree, located bifurcations and
windows narrower than a step in the sweep picture, marks and legend of the stability diagram.

Each test reads what the figure object shows (its lines, markers, arrows, legend) and compares it with
the data it was drawn from, written by hand or read from a run's file."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402

from ase_bubbles.cli import main  # noqa: E402
from ase_bubbles.plotting import (BIFURCATION_MARKERS, STRUCTURE_COLOURS, plot_file, sweep_figure,  # noqa: E402
                                  tree_figure)
from ase_bubbles.storage import read_sweep  # noqa: E402


def _gid(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def _legend(ax, legend=None):
    """The legend's entries: texts, and for each the artists drawn as its key (several for a tuple key)."""
    from matplotlib.offsetbox import DrawingArea, HPacker, TextArea

    entries = []

    def walk(box):
        children = box.get_children()
        if isinstance(box, HPacker) and len(children) == 2 and isinstance(children[0], DrawingArea) \
                and isinstance(children[1], TextArea):
            entries.append((children[1].get_text(), children[0].get_children()))
            return
        for child in children:
            if hasattr(child, "get_children"):
                walk(child)

    walk(legend or ax.get_legend())
    return [text for text, _ in entries], [keys for _, keys in entries]


def _hand_made_tree():
    """A main path of five steps with a pitchfork at 4.95 and a fold at 4.75 (the path jumps from
    4.8 to 4.7); a branch from the pitchfork over 4.9, 4.8 (its state at 4.8 not converged) that
    joins the main path at 4.8."""
    main = {"length": np.array([5.0, 4.9, 4.8, 4.7, 4.6]),
            "cap_force": np.array([[0.10, 0.10], [0.20, 0.20], [0.30, 0.30], [0.05, 0.05], [0.15, 0.15]]),
            "energy": np.array([1.0, 1.1, 1.2, 1.3, 1.4]), "converged": np.ones(5, bool),
            "structure": np.array(["straight", "buckled", "buckled", "doublet", "doublet"], dtype=object),
            "bifurcation_length": np.array([4.95, 4.75]),
            "bifurcation_kind": np.array(["pitchfork", "fold"], dtype=object)}
    branch = {"length": np.array([4.9, 4.8]), "cap_force": np.array([[0.25, 0.25], [0.35, 0.35]]),
              "energy": np.array([1.05, 1.15]), "converged": np.array([True, False]),
              "structure": np.array(["zipper", "zipper"], dtype=object), "parent": 0, "bifurcation": 0, "side": 1,
              "depth": 1, "joined_into": 0, "joined_at": 4.8}
    return {**main, "branches": {"1": branch}}, {"model": "mw", "n": 4, "k": 0.4, "param_gamma": 1.0,
                                                 "units_force": "gamma*D", "units_energy": "gamma*D^2"}


def test_tree_figure_draws_each_branch_the_bifurcations_by_kind_and_the_jump():
    data, attrs = _hand_made_tree()
    fig = tree_figure(data, attrs)
    ax_f, ax_e = fig.axes
    # the main path: two pieces, cut at the fold
    pieces = [(list(line.get_xdata()), list(line.get_ydata())) for line in _gid(ax_f, "branch 0")]
    assert pieces == [([5.0, 4.9, 4.8], [0.10, 0.20, 0.30]), ([4.7, 4.6], [0.05, 0.15])]
    assert all(line.get_linewidth() > 2 and to_rgb(line.get_color()) == (0, 0, 0) for line in _gid(ax_f, "branch 0"))
    # the branch: its own line, its unconverged state left out, thinner and coloured
    (branch,) = _gid(ax_f, "branch 1")
    assert list(branch.get_xdata()) == [4.9, 4.8] and branch.get_ydata()[0] == 0.25
    assert np.isnan(branch.get_ydata()[1]) and branch.get_linewidth() < 2
    # energy relative to the main path: 0 on it, 1.05 - 1.1 on the branch at 4.9
    np.testing.assert_allclose(np.concatenate([line.get_ydata() for line in _gid(ax_e, "branch 0")]), 0.0)
    assert _gid(ax_e, "branch 1")[0].get_ydata()[0] == pytest.approx(-0.05)
    # the pitchfork on the path halfway between 5.0 and 4.9, the fold at the last state before it
    (pitchfork,) = _gid(ax_f, "bifurcation: pitchfork")
    (fold,) = _gid(ax_f, "bifurcation: fold")
    assert pitchfork.get_marker() == BIFURCATION_MARKERS["pitchfork"] != fold.get_marker()
    np.testing.assert_allclose([pitchfork.get_xdata()[0], pitchfork.get_ydata()[0]], [4.95, 0.15])
    np.testing.assert_allclose([fold.get_xdata()[0], fold.get_ydata()[0]], [4.75, 0.30])
    # the jump: an arrow from the fold to the state the path lands in
    (jump,) = [t for t in ax_f.texts if t.get_gid() == "jump"]
    np.testing.assert_allclose([jump.xyann, jump.xy], [[4.75, 0.30], [4.7, 0.05]])
    # the branch leaves the pitchfork: a dotted line from the marker to its first state
    (origin,) = _gid(ax_f, "origin")
    np.testing.assert_allclose([origin.get_xdata(), origin.get_ydata()], [[4.95, 4.9], [0.15, 0.25]])
    texts, _ = _legend(ax_f)
    assert texts[:2] == ["main path", "branch 1: zipper\n  (joins the main path at 4.800)"]
    assert {"pitchfork", "fold", "jump past a fold"} <= set(texts)
    assert ax_f.get_xlim()[0] > ax_f.get_xlim()[1]  # compression reads left to right
    plt.close(fig)


def test_plot_of_a_branch_tree_file_is_its_bifurcation_diagram(tmp_path, capsys):
    """MW N = 10, k/γ = 0.45, L 10 -> 5.1 D: the twisted zipper leaves the path at a pitchfork
    (tests/test_branches.py); ``sweep --branches --plot`` and ``plot tree.h5`` draw the tree."""
    out, png = tmp_path / "tree.h5", tmp_path / "tree.png"
    assert main(["sweep", "--n", "10", "--k", "0.45", "--to", "5.1", "--step", "0.05",
                 "--branches", "--out", str(out), "--plot", str(png), "--no-progress"]) in (0, 1)
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert plot_file(str(out), str(tmp_path / "again.png")) == "branch tree"
    assert main(["plot", str(out), "--out", str(tmp_path / "cli.png")]) == 0
    assert "(branch tree picture of" in capsys.readouterr().out
    data, attrs = read_sweep(str(out))
    assert len(data["branches"]) >= 1
    fig = tree_figure(data, attrs)
    ax_f = fig.axes[0]
    # one line (or pieces cut at folds) per branch, drawn through its recorded lengths
    for index, branch in [("0", data), *data["branches"].items()]:
        lines = _gid(ax_f, f"branch {index}")
        np.testing.assert_allclose(np.concatenate([line.get_xdata() for line in lines]), branch["length"])
    # every located bifurcation of every branch is marked with its kind's marker
    kinds = list(data["bifurcation_kind"]) + [k for b in data["branches"].values() for k in b.get("bifurcation_kind", [])]
    for kind in set(kinds):
        (marks,) = _gid(ax_f, f"bifurcation: {kind}") or [None]
        assert len(marks.get_xdata()) == kinds.count(kind)
    jumps = [t for t in ax_f.texts if t.get_gid() == "jump"]
    assert len(jumps) == kinds.count("fold")
    texts, _ = _legend(ax_f)
    assert texts[0] == "main path" and any(t.startswith("branch 1: twisted zipper") for t in texts)
    plt.close(fig)


def test_a_located_state_narrower_than_a_step_is_a_diamond_listed_in_the_legend():
    """Between the steps at 5.0 and 4.9 the path passes through a zipper located only by the bisection
    (4.95 -> 4.949): drawn as a diamond in the zipper's colour, in the structure legend, and named in the
    first legend; the bands on either side end at the two transitions."""
    data = {"length": np.array([5.1, 5.0, 4.9, 4.8]), "structure": np.array(["inhomogeneous"] * 4, dtype=object),
            "notation": np.array([""] * 4, dtype=object), "contacts": np.full((4, 3), 2),
            "cap_force": np.full((4, 2), 0.1), "converged": np.ones(4, bool),
            "transition_length": np.array([4.95, 4.949]),
            "transition_bracket": np.array([[4.9502, 4.9498], [4.9492, 4.9488]]),
            "transition_from": np.array(["inhomogeneous", "zipper"], dtype=object),
            "transition_to": np.array(["zipper", "inhomogeneous"], dtype=object),
            "transition_reproduced": np.ones(2, bool)}
    fig = sweep_figure(data, {"model": "mw", "n": 3, "k": 0.4})
    ax_f, ax_s = fig.axes[:2]
    (window,) = _gid(ax_s, "window")
    assert window.get_xdata()[0] == pytest.approx(4.9495) and window.get_marker() == "D"
    assert to_rgb(window.get_markerfacecolor()) == pytest.approx(to_rgb(STRUCTURE_COLOURS["zipper"]))
    spans = sorted((round(p.get_x(), 6), round(p.get_x() + p.get_width(), 6)) for p in ax_s.patches)
    assert (4.949, 4.95) in spans and (4.85, 4.949) in spans and (4.95, 5.05) in spans
    structures = [t.get_text() for t in ax_f.get_legend().get_texts()]  # the structure legend (the last drawn)
    assert structures == ["zipper", "inhomogeneous"]
    texts, keys = _legend(ax_f, ax_f.artists[0])
    (diamonds,) = [k for t, k in zip(texts, keys) if t == "located state narrower than\na step (◆ in the strip)"]
    assert [to_rgb(d.get_markerfacecolor()) for d in diamonds] == [to_rgb(STRUCTURE_COLOURS["zipper"])]
    plt.close(fig)


def _column(lengths, labels, **more):
    return {"length": np.asarray(lengths, dtype=float), "structure": np.array(labels, dtype=object),
            "notation": np.array([""] * len(labels), dtype=object), **more}


def test_diagram_marks_bifurcations_and_lists_not_computed_only_when_something_is_hatched():
    from ase_bubbles.protocol.diagram import Column, Diagram
    from ase_bubbles.plotting import diagram_figure

    lengths = [6.0, 5.5, 5.0, 4.5, 4.0]
    labels = ["straight", "buckled", "buckled", "doublet", "doublet"]
    full = [Column(k, _column(lengths, labels, bifurcation_length=np.array([5.7, 4.7]),
                              bifurcation_kind=np.array(["pitchfork", "fold"], dtype=object)))
            for k in (0.0, 0.1, 0.2)]
    fig = diagram_figure(Diagram({"model": "mw", "n": 6, "ks": [0.0, 0.1, 0.2]}, full))
    ax = fig.axes[0]
    texts, handles = _legend(ax)
    assert "not computed" not in texts  # every k computed, every column spans the whole L range
    marks = {kind: np.array([(x, y) for line in _gid(ax, f"bifurcation: {kind}")
                             for x, y in zip(line.get_xdata(), line.get_ydata())]) for kind in ("pitchfork", "fold")}
    np.testing.assert_allclose(marks["pitchfork"], [[5.7, 0.0], [5.7, 0.1], [5.7, 0.2]])
    np.testing.assert_allclose(marks["fold"], [[4.7, 0.0], [4.7, 0.1], [4.7, 0.2]])
    assert len({line.get_marker() for kind in marks for line in _gid(ax, f"bifurcation: {kind}")}) == 2
    assert {"pitchfork (located bifurcation)", "fold (located bifurcation)"} <= set(texts)
    # the hard-sphere diamonds (N = 6: doublet, zipper) in the legend in the colours they are drawn in
    drawn = {line.get_gid(): to_rgb(line.get_markerfacecolor()) for line in ax.get_lines()
             if str(line.get_gid()).startswith("hard spheres")}
    assert len(drawn) >= 2
    (entry,) = [k for t, k in zip(texts, handles) if t.startswith("hard spheres")]
    keys = [to_rgb(h.get_markerfacecolor()) for h in entry if h.get_marker() == "D"]
    assert sorted(keys) == sorted(set(drawn.values())) and (1.0, 1.0, 1.0) not in keys
    plt.close(fig)
    # k = 0.1 requested but not computed, and a column stopping short: hatched, and listed
    for columns in ([full[0], full[2]], [full[0], full[1], Column(0.2, _column(lengths[:3], labels[:3]))]):
        fig = diagram_figure(Diagram({"model": "mw", "n": 6, "ks": [0.0, 0.1, 0.2]}, columns))
        assert "not computed" in _legend(fig.axes[0])[0]
        plt.close(fig)


def test_cycle_picture_agrees_with_the_printed_hysteresis(tmp_path, capsys):
    """Soft N = 6, k/k_b = 0.3, L 6 -> 4.5 -> 6: at the decompressed end L = N (no contact loaded) the
    decompression half shows the compression's structure, and the picture ticks exactly the lengths
    the text says differ."""
    from ase_bubbles.protocol.diagram import read_diagram
    from ase_bubbles.plotting import diagram_figure

    out = tmp_path / "c.h5"
    assert main(["diagram", "--model", "soft", "--n", "6", "--k", "0.3", "--to", "4.5", "--step", "0.1", "--cycle",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    diag = read_diagram(str(out))
    (column,) = diag.columns
    differ = column.data["hysteresis_length"]
    assert f"labels differ at {len(differ)} lengths" in printed
    fig = diagram_figure(diag)
    ax = fig.axes[0]
    ticks = [x for line in ax.get_lines() if line.get_marker() == "|" for x in line.get_xdata()]
    np.testing.assert_allclose(sorted(ticks), sorted(differ))
    at_n = [p for p in ax.patches if p.get_x() <= 6.0 <= p.get_x() + p.get_width() and p.get_height() < 0.2
            and p.get_facecolor()[3] > 0 and p.get_width() < 1]
    lower = [p for p in at_n if p.get_y() < 0.3]
    upper = [p for p in at_n if p.get_y() >= 0.3]
    assert lower and upper
    assert {to_rgb(p.get_facecolor()) for p in upper} == {to_rgb(p.get_facecolor()) for p in lower}
    plt.close(fig)
