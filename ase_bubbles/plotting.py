"""Pictures of sweeps, single relaxed states and stability diagrams.

Units: L in D; forces in k_b·D or γD (as recorded in the file's ``units_force``);
the trap as the ratio k/k_b or k/γ.
"""

import os

import numpy as np

from .storage import atomic_write
from .validation import check_outputs

#: Names of the models in titles; soft spheres carry their overlap law.
MODEL_TITLES = {"mw": "Morse–Witten", "soft": "Soft spheres"}
LAW_TITLES = {"hooke": "Hookean", "hertz": "Hertzian"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pretty_unit(text):
    """'gamma*D^2' → 'γ·D²': a file's unit attribute as printed on an axis."""
    return str(text).replace("gamma", "γ").replace("*", "·").replace("^2", "²")


def trap_ratio(attrs):
    """The trap as the paper's ratio k/γ or k/k_b from a file's root attributes.

    Sweep files store the trap constant ``k`` (ratio × the model's stiffness
    ``param_gamma`` or ``param_k_b``); diagram columns store the ratio itself.
    """
    unit = attrs.get("param_gamma", 1.0) if attrs.get("model") == "mw" else attrs.get("param_k_b", 1.0)
    return float(attrs.get("k", 0.0)) / float(unit or 1.0)


def model_title(attrs, k=True):
    """'Morse–Witten, N = 10, k/γ = 0.4' or 'Soft spheres (Hookean), N = 10, k/k_b = 0.4'.

    A scene's file is named by its scene: "scene 'lathe': Soft spheres ...".
    """
    model = attrs.get("model", "")
    name = MODEL_TITLES.get(model, str(model))
    if model == "soft":
        from .calculators import SoftSpheres

        law = attrs.get("param_law", SoftSpheres.default_parameters["law"])
        name += f" ({LAW_TITLES.get(law, law)})"
    parts = [name, f"N = {attrs.get('n', '?')}"]
    if k:
        parts.append(f"{'k/γ' if model == 'mw' else 'k/k_b'} = {trap_ratio(attrs):.4g}")
    title = ", ".join(parts)
    scene = attrs.get("scene")
    if isinstance(scene, dict) and scene.get("name"):
        leg = attrs.get("scene_leg")
        title = f"scene '{scene['name']}'{f' ({leg})' if leg else ''}: {title}"
    return title


def plot_sweep(data, attrs, path):
    """Write :func:`sweep_figure` of a sweep to ``path`` (format from the extension, PNG by default).

    Parameters
    ----------
    data, attrs : dict
        As returned by :func:`ase_bubbles.storage.read_sweep` (or a
        :class:`~ase_bubbles.protocol.sweep.SweepResult`'s ``data`` and ``attrs``).
    path : str
        Output image; written atomically.

    Returns
    -------
    str
        ``path``.
    """
    _save(sweep_figure(data, attrs), path, dpi=120)
    return path


def along_parameter(data, attrs):
    """``(data, x label)``: a sweep's datasets with its swept parameter's values in the place of the lengths.

    For a sweep in L (``sweep_parameter`` 'L' or absent) ``data`` itself and 'L / D'; for one in k
    (:func:`ase_bubbles.protocol.sweep.sweep` with ``vary='k'``) a copy whose ``length``,
    ``transition_length``, ``transition_bracket``, ``bifurcation_length``, ... hold the trap ratios of
    ``k``, ``transition_k``, ``transition_k_bracket``, ... (k/γ or k/k_b), and 'k/γ' or 'k/k_b'.
    """
    if attrs.get("sweep_parameter", "L") != "k":
        return data, "L / D"
    unit = trap_ratio({**attrs, "k": 1.0})
    unit = 1.0 / unit if unit else 1.0
    out = dict(data)
    for key in list(data):
        for suffix, target in (("_k_bracket", "_bracket"), ("_k", "_length")):
            if key.endswith(suffix):
                out[key[: -len(suffix)] + target] = np.asarray(data[key], dtype=float) / unit
    out["length"] = np.asarray(data["k"], dtype=float) / unit
    return out, ("k/γ" if attrs.get("model") == "mw" else "k/k_b") + f" (L = {float(attrs.get('sweep_length', 0)):.4g} D)"


def sweep_figure(data, attrs):
    """A three-panel matplotlib figure of a sweep against L/D (compression reads left to right).

    Top: the force on the caps, with unconverged steps marked.  Middle: the
    structure of every step as coloured bands (:data:`STRUCTURE_COLOURS`), cut
    at the located transitions.  Bottom: contacts per bubble (caps included)
    on an integer colour scale.  The located transitions (``transition_*``
    datasets) are dashed vertical lines through all panels, dotted where the
    bisection did not reproduce the lower state (a branch choice).

    Parameters
    ----------
    data, attrs : dict
        As for :func:`plot_sweep`.

    Returns
    -------
    matplotlib.figure.Figure
        Axes: cap force, structure, contacts, and the contacts' colour bar.
    """
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    data, xlabel = along_parameter(data, attrs)
    length = np.asarray(data["length"], dtype=float)
    if length.size == 0:
        raise ValueError("the sweep has no recorded step: nothing to plot")
    contacts = np.asarray(data["contacts"])
    cap_force = np.asarray(data["cap_force"], dtype=float)
    fig, (ax_f, ax_s, ax_c) = plt.subplots(3, 1, figsize=(8, 7.2), sharex=True, constrained_layout=True,
                                           gridspec_kw={"height_ratios": [3.0, 0.55, 2.4]})
    if np.abs(cap_force[:, 0] - cap_force[:, 1]).max() <= 1e-3 * max(np.abs(cap_force).max(), 1e-300):
        ax_f.plot(length, cap_force.mean(axis=1), color="k", lw=1.2, marker=".", ms=3, label="caps")
    else:  # e.g. gravity: the caps carry different loads
        ax_f.plot(length, cap_force[:, 0], color="k", lw=1.2, marker=".", ms=3, label="cap at z = 0")
        ax_f.plot(length, cap_force[:, 1], color="0.5", lw=1.2, marker=".", ms=3, label="cap at z = L")
    bad = ~np.asarray(data["converged"]).astype(bool)
    if bad.any():
        ax_f.plot(length[bad], cap_force.mean(axis=1)[bad], "rx", ms=7, label="not converged")
    ax_f.set_ylabel(f"cap force [{pretty_unit(attrs.get('units_force', 'model unit'))}]")
    ax_f.set_title(model_title(attrs, k=attrs.get("sweep_parameter", "L") != "k"))

    lengths = data.get("bifurcation_length", [])
    if len(lengths):  # on the cap force of the path, between the recorded steps around each
        order = np.argsort(length)
        y = np.interp(lengths, length[order], cap_force.mean(axis=1)[order])
        for kind in _mark_bifurcations(ax_f, lengths, data["bifurcation_kind"], y):
            ax_f.plot([], [], **_bifurcation_style(kind), label=f"{kind} (located bifurcation)")

    # the structure of every step, as bands between the midpoints (or the located transitions);
    # located windows narrower than a step also as diamonds, which stay visible at any width
    seen, windows = [], []
    for high, low, label, window in _column_intervals(data):
        ax_s.axvspan(min(high, low), max(high, low), color=STRUCTURE_COLOURS.get(label, "#ffffff"), lw=0)
        if window:
            windows.append((0.5 * (high + low), label))
        if label not in seen:
            seen.append(label)
    for x, label in windows:
        ax_s.plot([x], [0.5], ls="", **_window_style(label), gid="window")
    ax_s.set_yticks([])
    ax_s.set_ylabel("structure", rotation=0, ha="right", va="center")
    notations = dict(zip(data["structure"], data["notation"]))
    handles = [Patch(facecolor=STRUCTURE_COLOURS.get(lab, "#ffffff"), edgecolor="k", lw=0.5,
                     label=f"{lab} ({notations[lab]})" if notations.get(lab) else lab)
               for lab in STRUCTURE_COLOURS if lab in seen]
    structure_legend = {"handles": handles, "loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8,
                        "frameon": False, "title": "structure", "title_fontsize": 8}

    # contacts per bubble on a discrete, integer colour scale
    top = max(int(contacts.max()) if contacts.size else 0, 1)
    cmap = ListedColormap(plt.get_cmap("viridis")(np.linspace(0.0, 1.0, top + 1)))
    norm = BoundaryNorm(np.arange(top + 2) - 0.5, cmap.N)
    order = np.argsort(length)
    sl = length[order]
    if len(sl) > 1:
        edges = np.concatenate([[1.5 * sl[0] - 0.5 * sl[1]], 0.5 * (sl[1:] + sl[:-1]), [1.5 * sl[-1] - 0.5 * sl[-2]]])
    else:
        edges = sl[0] + np.array([-0.05, 0.05])
    mesh = ax_c.pcolormesh(edges, np.arange(contacts.shape[1] + 1) + 0.5, contacts[order].T, cmap=cmap, norm=norm,
                           shading="flat")
    step = max(1, int(np.ceil((top + 1) / 12)))
    # in the margin the structure legend opens, so that the three panels keep one width
    fig.colorbar(mesh, cax=ax_c.inset_axes([1.03, 0.0, 0.03, 1.0]), label="contacts (caps included)",
                 ticks=np.arange(0, top + 1, step))
    ax_c.set_ylabel("bubble")
    ax_c.yaxis.get_major_locator().set_params(integer=True)
    ax_c.set_xlabel(xlabel)

    lengths = np.asarray(data.get("transition_length", []), dtype=float)
    reproduced = np.asarray(data.get("transition_reproduced", np.ones(len(lengths), bool))).astype(bool)
    for x, ok in zip(lengths, reproduced):
        for ax in (ax_f, ax_s, ax_c):
            ax.axvline(x, color="crimson", lw=0.8, alpha=0.8, ls="--" if ok else ":")
    if len(lengths):
        ax_f.plot([], [], color="crimson", lw=0.8, ls="--", label="located transition")
    if not reproduced.all():
        ax_f.plot([], [], color="crimson", lw=0.8, ls=":", label="transition not reproduced\n(branch choice)")
    handles, texts = ax_f.get_legend_handles_labels()
    if windows:  # one entry, a diamond in the colour of each such state
        handles.append(tuple(plt.Line2D([], [], ls="", **_window_style(lab))
                             for lab in dict.fromkeys(label for _, label in windows)))
        texts.append("located state narrower than\na step (◆ in the strip)")
    ax_f.add_artist(ax_f.legend(handles, texts, fontsize=8, loc="best", handler_map=_tuple_handler()))
    ax_f.legend(**structure_legend)  # the main legend: constrained layout makes room for it
    high, low = edges[-1], edges[0]
    ax_c.set_xlim(high, low) if length[0] >= length[-1] else ax_c.set_xlim(low, high)
    return fig


def plot_run(data, attrs, path):
    """The picture of a finished sweep: :func:`plot_tree` if it followed branches (``data['branches']``),
    else :func:`plot_sweep`.  Returns the kind drawn, ``'branch tree'`` or ``'sweep'``."""
    if "branches" in data:
        plot_tree(data, attrs, path)
        return "branch tree"
    plot_sweep(data, attrs, path)
    return "sweep"


def plot_tree(data, attrs, path):
    """Write :func:`tree_figure` of a ``sweep --branches`` file to ``path`` (format from the extension).

    Returns
    -------
    str
        ``path``.
    """
    _save(tree_figure(data, attrs), path, dpi=120)
    return path


def tree_branches(data):
    """The main path and the branches of a branch tree's datasets, main path first, as ``(index, datasets)``.

    ``data`` is a sweep file's datasets with a ``branches`` group
    (:func:`ase_bubbles.protocol.branches.branch_groups`); the main path gets ``parent`` −1 and
    ``joined_into`` −1 like a branch that leaves nothing and joins nothing.
    """
    main = {**{key: value for key, value in data.items() if key != "branches"}, "parent": -1, "bifurcation": -1,
            "joined_into": -1, "joined_at": float("nan")}
    groups = sorted(data.get("branches", {}).items(), key=lambda item: int(item[0]))
    return [(0, main)] + [(int(index), group) for index, group in groups]


def _on_main(main, lengths, values):
    """``values`` (one per length) minus the main path's energy at the same recorded length (NaN elsewhere)."""
    grid, energy = np.asarray(main["length"], dtype=float), np.asarray(main["energy"], dtype=float)
    out = np.full(len(lengths), np.nan)
    for i, length in enumerate(lengths):
        hit = np.flatnonzero(np.abs(grid - length) <= 1e-9)
        if hit.size:
            out[i] = values[i] - energy[hit[0]]
    return out


def tree_figure(data, attrs):
    """The bifurcation diagram of a branch tree: cap force and energy relative to the main path against L/D.

    Every branch of the tree (:func:`tree_branches`) is a line of its own through its
    stable (converged) states, the main path thick and black; each located
    bifurcation is a marker shaped by its kind (:data:`BIFURCATION_MARKERS`) on the
    branch that loses stability there (at the located L, between the recorded steps
    around it; at a fold, at the last state before it); a fold ends the line and an
    arrow goes from it to the state the path jumps to (its next recorded step); a
    dotted line goes from the bifurcation a branch leaves to its first state.  The
    energy panel is E − E_main at the main path's lengths (0 on the main path; with
    the paper's contact forces only a difference of stored energies,
    :mod:`ase_bubbles.protocol.branches`).

    Parameters
    ----------
    data, attrs : dict
        A sweep file's datasets and attributes with a ``branches`` group
        (:func:`ase_bubbles.storage.read_sweep`; or a SweepResult's ``data``, ``attrs``).

    Returns
    -------
    matplotlib.figure.Figure
        Axes: cap force, energy − main path's.  Artists carry a ``gid``: ``'branch <i>'``
        (lines), ``'bifurcation: <kind>'``, ``'jump'`` (arrows), ``'origin'`` (dotted).
    """
    plt = _pyplot()

    tree = tree_branches(data)
    main = tree[0][1]
    if len(main["length"]) == 0:
        raise ValueError("the sweep has no recorded step: nothing to plot")
    fig, (ax_f, ax_e) = plt.subplots(2, 1, figsize=(9, 7), sharex=True, constrained_layout=True,
                                     gridspec_kw={"height_ratios": [3, 2]})
    colours = plt.get_cmap("tab10")
    points = {}  # (branch, bifurcation) -> (L, cap force, relative energy) where it is marked
    handles, kinds, jumps = [], [], False
    for index, branch in tree:
        length = np.asarray(branch["length"], dtype=float)
        ok = np.asarray(branch["converged"]).astype(bool)
        force = np.where(ok, np.asarray(branch["cap_force"], dtype=float).mean(axis=1), np.nan)
        energy = np.where(ok, _on_main(main, length, np.asarray(branch["energy"], dtype=float)), np.nan)
        style = ({"color": "k", "lw": 2.4, "zorder": 3} if index == 0 else
                 {"color": colours((index - 1) % 10), "lw": 1.3, "zorder": 4})
        # the located bifurcations of this branch, and where a fold cuts its line
        cuts, marks = [], []
        for b, (at, kind) in enumerate(zip(branch.get("bifurcation_length", []), branch.get("bifurcation_kind", []))):
            after = np.flatnonzero((length - at) * np.sign(length[-1] - length[0]) > 0)
            s = int(after[0]) if after.size else len(length)
            if s == 0:
                continue
            if kind == "fold" or s == len(length):
                y = (force[s - 1], energy[s - 1])
            else:  # the branch goes on through it: between the recorded steps around it
                w = (at - length[s - 1]) / (length[s] - length[s - 1])
                y = tuple(v[s - 1] + w * (v[s] - v[s - 1]) for v in (force, energy))
            points[(index, b)] = (at, *y)
            marks.append((at, str(kind), y))
            if kind == "fold" and s < len(length):
                cuts.append(s)
                for ax, v, yv in ((ax_f, force, y[0]), (ax_e, energy, y[1])):
                    ax.annotate("", xy=(length[s], v[s]), xytext=(at, yv), gid="jump", zorder=6,
                                arrowprops={"arrowstyle": "->", "color": "crimson", "lw": 1.1, "shrinkA": 3,
                                            "shrinkB": 2})
                jumps = True
        for a, b in zip([0, *cuts], [*cuts, len(length)]):
            for ax, v in ((ax_f, force), (ax_e, energy)):
                ax.plot(length[a:b], v[a:b], marker=".", ms=3, gid=f"branch {index}", **style)
        for ax, k in ((ax_f, 1), (ax_e, 2)):
            drawn = _mark_bifurcations(ax, [m[0] for m in marks], [m[1] for m in marks], [m[2][k - 1] for m in marks])
            for kind in drawn:
                if kind not in kinds:
                    kinds.append(kind)
        origin = points.get((int(branch["parent"]), int(branch["bifurcation"])))
        if origin is not None:
            for ax, v, y in ((ax_f, force, origin[1]), (ax_e, energy, origin[2])):
                ax.plot([origin[0], length[0]], [y, v[0]], ls=":", lw=1.0, color=style["color"], gid="origin")
        labels = list(branch["structure"])
        sequence = " → ".join(lab for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1])
        if index == 0:
            text = "main path"
        else:
            text = f"branch {index}: {sequence}"
            into = int(branch["joined_into"])
            if into >= 0:
                text += (f"\n  (joins {'the main path' if into == 0 else f'branch {into}'} "
                         f"at {float(branch['joined_at']):.3f})")
        handles.append(plt.Line2D([], [], **{**style, "lw": min(style["lw"], 2.0)}, label=text))
    handles += [plt.Line2D([], [], **_bifurcation_style(kind), label=kind) for kind in kinds]
    if jumps:
        handles.append(plt.Line2D([], [], color="crimson", lw=1.1, marker=">", ms=5, markevery=[-1],
                                  label="jump past a fold"))
    if len(tree) > 1:
        handles.append(plt.Line2D([], [], color="0.3", lw=1.0, ls=":", label="branch leaves\nthe bifurcation"))
    unit = pretty_unit(attrs.get("units_force", "model unit"))
    energy_unit = pretty_unit(attrs.get("units_energy", unit.replace("·D", "·D²")))
    ax_f.set_ylabel(f"cap force [{unit}]")
    ax_e.set_ylabel(f"E − E(main path) [{energy_unit}]")
    ax_e.axhline(0.0, color="0.8", lw=0.8, zorder=0)
    ax_e.set_xlabel("L / D")
    ax_f.set_title(f"{model_title(attrs)} — bifurcation diagram ({len(tree) - 1} "
                   f"branch{'' if len(tree) == 2 else 'es'} besides the main path)")
    ax_f.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    grid = np.asarray(main["length"], dtype=float)
    ax_e.set_xlim(grid[0], grid[-1])  # compression from left to right, as in the sweep picture
    return fig


def plot_state(positions, diameters, length, path, axis=(0.0, 0.0), title=None, planes=None,
               cylinder_diameter=None):
    """Side views (x–z and y–z, seen across the tube) of one relaxed state, the caps and any wall.

    Parameters
    ----------
    positions : (N, 3) array
        Centres in D (cell frame: the tube's axis at ``axis``).
    diameters : (N,) array
        Bubble diameters in D.
    length : float
        Cap separation L in D.
    path : str
        Output image (format from the extension); written atomically.
    axis : (2,) array
        The tube's axis (x, y) in D.
    title : str, optional
        Figure title (the cap separation is added).
    planes : sequence of (point, normal), optional
        The caps as planes (D; default: flat caps at z = 0 and z = L).
    cylinder_diameter : float, optional
        Draw the cylinder wall of this diameter (D).

    Returns
    -------
    str
        ``path``.
    """
    plt = _pyplot()
    from matplotlib.patches import Circle

    pos = np.asarray(positions, dtype=float) - [*np.asarray(axis, dtype=float)[:2], 0.0]
    radii = 0.5 * np.asarray(diameters, dtype=float)
    if planes is None:
        planes = np.array([[[0, 0, 0], [0, 0, 1]], [[0, 0, length], [0, 0, -1]]], float)
    fig, axes = plt.subplots(1, 2, figsize=(6, 2.4 + 0.45 * length), constrained_layout=True)
    span = max(1.5, float(np.abs(pos[:, :2]).max() + radii.max()) + 0.3)
    if cylinder_diameter:
        span = max(span, 0.5 * cylinder_diameter + 0.3)
    for k, ax in enumerate(axes):
        for index, (x, r) in enumerate(zip(pos[:, [k, 2]], radii)):
            ax.add_patch(Circle(x, r, facecolor=plt.get_cmap("tab20")(index % 20), alpha=0.35, edgecolor="k",
                                lw=0.8))
        u = np.linspace(-span, span, 2)
        for point, normal in planes:  # the cap's trace in this view: n_k u + n_z (z − z0) = 0
            ax.plot(u, point[2] - normal[k] * u / normal[2], "k-", lw=2.5)
        if cylinder_diameter:
            for side in (-0.5 * cylinder_diameter, 0.5 * cylinder_diameter):
                ax.axvline(side, color="0.4", lw=2)
        ax.set(xlim=(-span, span), ylim=(-0.5, length + 0.5), aspect="equal",
               xlabel=("x", "y")[k] + " / D (from the axis)", ylabel="z / D")
    axes[1].annotate("", xy=(0.85 * span, length), xytext=(0.85 * span, 0.0),
                     arrowprops={"arrowstyle": "<->", "color": "crimson", "lw": 1.2})
    axes[1].text(0.8 * span, 0.5 * length, f"L = {length:.4g} D", color="crimson", rotation=90, ha="right",
                 va="center", fontsize=9)
    fig.suptitle(f"{title}\nL = {length:.4g} D" if title else f"L = {length:.4g} D", fontsize=10)
    _save(fig, path, dpi=110)
    return path


def gallery_figure(states, title=None):
    """Side views of several relaxed chains in one figure, one row each, as the paper's Figure 1
    shows its photographs: the tube axis z horizontal, caps as vertical bars at z = 0 and L.

    Each chain is seen across the tube along the direction that shows its zig-zag face-on (the
    horizontal offset from the axis is the one of largest spread, the principal direction of the
    centres' x, y about the axis), so a planar chain is seen in its plane.  Flat caps.

    Parameters
    ----------
    states : sequence of dict
        One per row, top to bottom: ``positions`` (N, 3) and ``diameters`` (N,) in D, ``length``
        (L, D), ``axis`` (2,) in D, and ``label`` (the name written beside it).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        One axes per state (its circles' gid ``'bubble'``), titled on the left with N and on the
        right with the label.
    """
    plt = _pyplot()
    from matplotlib.patches import Circle

    if not len(states):
        raise ValueError("no state to draw")
    longest = max(float(s["length"]) for s in states)
    fig, axes = plt.subplots(len(states), 1, figsize=(9, 0.9 * len(states) + 0.8), squeeze=False,
                             constrained_layout=True)
    for ax, state in zip(axes[:, 0], states):
        pos = np.asarray(state["positions"], dtype=float)
        off = pos[:, :2] - np.asarray(state.get("axis", (0.0, 0.0)), dtype=float)[:2]
        # the principal direction of the offsets: the zig-zag seen face-on
        direction = np.linalg.eigh(off.T @ off)[1][:, -1] if np.abs(off).max() > 0 else np.array([1.0, 0.0])
        u = off @ direction
        for z, y, d in zip(pos[:, 2], u, np.asarray(state["diameters"], dtype=float)):
            ax.add_patch(Circle((z, y), 0.5 * d, facecolor="#f4c27a", edgecolor="k", lw=0.7, gid="bubble"))
        for z in (0.0, float(state["length"])):
            ax.axvline(z, color="k", lw=3)
        ax.set(xlim=(-0.4, longest + 0.4), ylim=(-1.1, 1.1), aspect="equal", xticks=[], yticks=[])
        for side in ax.spines.values():
            side.set_visible(False)
        ax.set_title(f"N = {len(pos)}", loc="left", fontsize=9, pad=2)
        ax.set_title(str(state["label"]), loc="right", fontsize=9, pad=2)
    axes[-1, 0].set_xticks(np.arange(0, int(longest) + 1, 2))
    axes[-1, 0].set_xlabel("z / D (along the tube)")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_gallery(states, path, title=None):
    """Write :func:`gallery_figure` of ``states`` to ``path`` (format from the extension), atomically;
    returns ``path``."""
    _save(gallery_figure(states, title), path, dpi=120)
    return path


def plot_file(path, out, overwrite=False):
    """Plot an ase_bubbles file of any kind (:func:`ase_bubbles.storage.file_kind`) to ``out``.

    ``out`` must not be ``path``, and an existing ``out`` is replaced only with ``overwrite``
    (both refused before drawing); it is locked while drawn (:func:`ase_bubbles.storage.output_lock`).

    A sweep with several steps gives :func:`plot_sweep`, or :func:`plot_tree` if it followed
    branches (``sweep --branches``); a single relaxed state
    (a scene's ``relax`` output) gives :func:`plot_state`; a diagram gives
    :func:`plot_diagram`.

    Returns
    -------
    str
        The kind of picture drawn: ``'sweep'``, ``'branch tree'``, ``'state'`` or ``'diagram'``.

    Raises
    ------
    ValueError
        Saying what the file is, when it is not a sweep or diagram with data.
    """
    from .storage import file_kind, output_lock

    if os.path.exists(path) and os.path.exists(out) and os.path.samefile(path, out):
        raise ValueError(f"out {out} is the input file {path}: give another picture file")
    check_outputs({"out": out}, overwrite=overwrite, images=("out",))
    kind = file_kind(path)
    with output_lock(out):
        return _plot_kind(path, kind, out)


def _plot_kind(path, kind, out):
    from .storage import read_sweep
    from .walls import cap_planes, is_flat

    if kind == "diagram":
        from .protocol.diagram import read_diagram

        plot_diagram(read_diagram(path), out)
        return kind
    data, attrs = read_sweep(path)
    if len(data["length"]) > 1:
        return plot_run(data, attrs, out)
    planes, caps = None, attrs.get("param_caps")
    axis = np.asarray(attrs.get("axis", (0.0, 0.0)), dtype=float)
    if caps is not None and not is_flat(caps):  # slanted or absent caps, from the calculator's parameter
        planes = cap_planes(caps, float(data["length"][0]), axis)[0]
    plot_state(data["positions"][0], attrs.get("diameters", np.ones(int(attrs["n"]))), float(data["length"][0]),
               out, axis=axis, title=f"{model_title(attrs)}: {data['structure'][0]}", planes=planes,
               cylinder_diameter=attrs.get("param_cylinder_diameter"))
    return "state"


def _save(fig, path, dpi):
    """Save ``fig`` atomically in the format of ``path``'s extension (PNG without one) and close it."""
    ext = os.path.splitext(path)[1][1:].lower() or "png"
    try:
        with atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=ext)
    finally:
        _pyplot().close(fig)


#: Colours of the named structures in a diagram (the paper colours the homogeneous ones;
#: 'inhomogeneous' stays white).  Keys are :data:`ase_bubbles.structures.LABELS`.
STRUCTURE_COLOURS = {
    "straight": "#d9d9d9", "buckled": "#bdbdbd", "doublet": "#fdd0a2", "zipper": "#fd8d3c",
    "twisted zipper": "#a63603", "2-2-0-A": "#9ecae1", "2-2-0-B": "#3182bd", "3-2-1": "#a1d99b",
    "3-2-1-B": "#31a354", "4-2-2": "#bcbddc", "3-3-0": "#756bb1", "inhomogeneous": "#ffffff",
}
#: Background of a diagram where nothing was computed (hatched), unlike 'inhomogeneous' (white).
NOT_COMPUTED_COLOUR = "#bdbdbd"
#: Table A1 structure -> the classifier label whose colour its hard-sphere marker takes.
_HARD_SPHERE_LABEL = {"doublet": "doublet", "zipper_end_corrected": "zipper", "zipper": "zipper",
                      "2-2-0-A": "2-2-0-A", "3-2-1": "3-2-1", "2-2-0-B": "2-2-0-B", "3-3-0": "3-3-0",
                      "4-2-2": "4-2-2"}


#: Marker of each kind of located bifurcation (:data:`ase_bubbles.protocol.bifurcations.KINDS`).
BIFURCATION_MARKERS = {"pitchfork": "o", "fold": "v", "complex pair": "s", "crossing": "^"}


def _bifurcation_style(kind):
    """Marker style of a bifurcation of ``kind`` (an unknown kind from another version: a cross)."""
    return {"ls": "", "marker": BIFURCATION_MARKERS.get(str(kind), "X"), "mfc": "w", "mec": "k", "mew": 1.0,
            "ms": 6, "color": "k"}


def _mark_bifurcations(ax, lengths, kinds, y):
    """A marker per located bifurcation at ``(lengths, y)``, shaped by kind (artists' gid
    ``'bifurcation: <kind>'``); returns the kinds drawn, in :data:`BIFURCATION_MARKERS` order."""
    lengths, kinds, y = np.asarray(lengths, dtype=float), np.asarray(kinds).astype(str), np.asarray(y, dtype=float)
    drawn = []
    for kind in [*BIFURCATION_MARKERS, *sorted(set(kinds) - set(BIFURCATION_MARKERS))]:
        hit = kinds == kind
        if hit.any():
            ax.plot(lengths[hit], y[hit], **_bifurcation_style(kind), zorder=5, gid=f"bifurcation: {kind}")
            drawn.append(kind)
    return drawn


def _window_style(label):
    """A diamond in the colour of structure ``label``: a located state narrower than a step."""
    return {"marker": "D", "ms": 7, "color": STRUCTURE_COLOURS.get(label, "#ffffff"), "mec": "k", "mew": 0.8}


def _tuple_handler():
    """Legend ``handler_map`` that draws a tuple of handles side by side (one entry, several colours)."""
    from matplotlib.legend_handler import HandlerTuple

    return {tuple: HandlerTuple(ndivide=None, pad=0.0)}




def _column_intervals(data, prefix=""):
    """(L_first, L_last, label, window) pieces of one sweep or column, in recorded order.

    ``prefix`` selects another sweep of the column (``'decompression_'``).

    Cut halfway between recorded steps, or at the bisected transition where
    one was located between them; the first and last pieces reach half a step
    beyond the first and last recorded L.  Where several transitions were located
    between two recorded steps (``transition_from``/``transition_to`` chain from one
    step's label to the next's), the states between them are pieces of their own
    with ``window`` True: located windows narrower than a step, which no recorded
    step samples.  Works for compression and expansion and for uneven (adaptive) steps.
    """
    length, labels = np.asarray(data[prefix + "length"], dtype=float), list(data[prefix + "structure"])
    if len(length) == 0:
        return []
    cuts = list(0.5 * (length[1:] + length[:-1]))  # a (first, last) pair where a window lies between
    tl = np.asarray(data.get(prefix + "transition_length", []), dtype=float)
    tb = np.asarray(data.get(prefix + "transition_bracket", np.zeros((0, 2))), dtype=float).reshape(-1, 2)
    after = list(data.get(prefix + "transition_to", []))
    windows = {}  # step index -> [(start, end, label)] between step i and i + 1
    for i in range(len(cuts)):
        if not len(tl):
            continue
        lo, hi = sorted((length[i], length[i + 1]))
        inside = np.flatnonzero((tb.min(axis=1) >= lo - 1e-12) & (tb.max(axis=1) <= hi + 1e-12))
        inside = inside[np.argsort((tl[inside] - length[i]) * np.sign(length[i + 1] - length[i]))]  # path order
        if labels[i] == labels[i + 1] and (len(inside) < 2 or len(after) != len(tl)):
            continue
        if len(inside):
            cuts[i] = tl[inside[0]]
        if len(inside) >= 2 and len(after) == len(tl):
            windows[i] = [(tl[a], tl[b], str(after[a])) for a, b in zip(inside[:-1], inside[1:])]
            cuts[i] = (cuts[i], tl[inside[-1]])
    first = 0.5 * (length[0] - length[1]) if len(length) > 1 else 0.025
    last = 0.5 * (length[-1] - length[-2]) if len(length) > 1 else -0.025
    pieces, start = [], length[0] + first
    for i, label in enumerate(labels):
        cut = cuts[i] if i < len(cuts) else length[-1] + last
        end, resume = cut if isinstance(cut, tuple) else (cut, cut)
        pieces.append((start, end, label, False))
        pieces += [(a, b, lab, True) for a, b, lab in windows.get(i, [])]
        start = resume
    return pieces


def plot_diagram(diag, path, hard_spheres=True, overlay=None, overlay_k_scale=0.5, boundaries=None):
    """Write :func:`diagram_figure` (the paper's Figure 3) to ``path``, atomically.

    Parameters are those of :func:`diagram_figure`; ``path`` is the output
    image (format from the extension, PNG by default).

    Returns
    -------
    str
        ``path``.
    """
    _save(diagram_figure(diag, hard_spheres, overlay, overlay_k_scale, boundaries), path, dpi=130)
    return path


def diagram_figure(diag, hard_spheres=True, overlay=None, overlay_k_scale=0.5, boundaries=None):
    """The paper's Figure 3: structure against L/D (x) and the trap ratio (y).

    Where no column was computed (a requested k not finished, lengths outside
    a column) the picture is hatched grey, listed as "not computed" only if some of
    it shows; the structure 'inhomogeneous' is white.  The located bifurcations of
    each column are marked by kind (:data:`BIFURCATION_MARKERS`; in the compression's
    half of the strip with ``cycle``), located states narrower than a step as diamonds
    in their structure's colour.

    Parameters
    ----------
    diag : ase_bubbles.protocol.diagram.Diagram
        Columns with a ``structure`` label per step.
    hard_spheres : bool
        Mark the hard-sphere lengths of Table A1 (k → 0) as diamonds at k = 0.
    overlay : Diagram, optional
        A second diagram (e.g. soft spheres) whose transitions are drawn as black
        lines, its k multiplied by ``overlay_k_scale`` (0.5 maps k/k_b to k/γ with the
        paper's k_b = γ/2).
    boundaries : dict, optional
        The ``boundary_*`` datasets (:func:`ase_bubbles.protocol.boundaries.boundary_arrays` or
        :func:`~ase_bubbles.protocol.boundaries.read_boundaries`): each curve drawn as a line in
        (L, k) over the sampled columns (pitchforks solid, folds dashed, contact events dotted), its
        end points as crosses.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    from matplotlib.patches import Patch, Rectangle

    from .hardspheres import STRUCTURES, applicable, hard_sphere_length

    if not diag.columns:
        raise ValueError("the diagram has no finished column: nothing to plot")
    requested = np.asarray(diag.attrs.get("ks", diag.ks), dtype=float).ravel()
    ks = np.union1d(diag.ks, requested)
    dk = np.diff(ks).min() if len(ks) > 1 else max(ks[0], 0.1)
    fig, ax = plt.subplots(figsize=(9, 5.5), constrained_layout=True)
    # what no column covers (columns not computed, lengths outside a column) is hatched grey
    ax.set_facecolor(NOT_COMPUTED_COLOUR)
    ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, facecolor=NOT_COMPUTED_COLOUR,
                           edgecolor="0.55", hatch="///", lw=0, zorder=0))
    seen, windows, kinds = {}, {}, {}
    cycled = coexisting = False
    for column in diag.columns:
        notations = dict(zip(column.data["structure"], column.data["notation"]))
        back = "decompression_length" in column.data
        cycled |= back
        # with a decompression: compression in the lower half of the strip, decompression in the upper
        for prefix, bottom, height in (("", -dk / 2, dk / 2 if back else dk), ("decompression_", 0.0, dk / 2)):
            if prefix and not back:
                continue
            for a, b, label, window in _column_intervals(column.data, prefix):
                ax.add_patch(Rectangle((min(a, b), column.k + bottom), abs(b - a), height,
                                       facecolor=STRUCTURE_COLOURS[label], edgecolor="none", zorder=1))
                seen.setdefault(label, notations.get(label, ""))
                if window:  # located, narrower than a step: a diamond stays visible
                    ax.plot([0.5 * (a + b)], [column.k + bottom + height / 2], ls="",
                            **{**_window_style(label), "ms": 5}, zorder=4, gid="window")
                    windows.setdefault(label)
        # the located bifurcations of the compression, in its half of the strip
        at = np.asarray(column.data.get("bifurcation_length", []), dtype=float)
        for kind in _mark_bifurcations(ax, at, column.data.get("bifurcation_kind", []),
                                       np.full(len(at), column.k - (dk / 4 if back else 0.0))):
            kinds.setdefault(kind)
        count = np.asarray(column.data.get("coexisting_count", []))
        if count.size:
            coexisting |= bool((count >= 2).any())
            length = np.asarray(column.data["length"])
            half = 0.5 * abs(length[1] - length[0]) if len(length) > 1 else 0.5
            for x in length[count >= 2]:
                ax.add_patch(Rectangle((x - half, column.k + (-dk / 2 if back else -dk / 2)), 2 * half,
                                       dk / 2 if back else dk, fill=False, hatch="...", edgecolor="k", lw=0, zorder=2))
        for x in column.data.get("hysteresis_length", []):
            ax.plot([x], [column.k], "|", color="k", ms=4, mew=0.8, zorder=3)
    rows = getattr(diag, "rows", [])
    for row in rows:  # sweeps in k at fixed L: each step a dot in its label's colour, transitions as ticks
        k = np.asarray(row.data["k"], dtype=float) / trap_ratio({**diag.attrs, "k": 1.0})
        ax.scatter(np.full(len(k), row.length), k, s=10, zorder=5, edgecolors="k", linewidths=0.4, gid="row",
                   c=[STRUCTURE_COLOURS.get(str(label), "#ffffff") for label in row.data["structure"]])
        for x in row.data.get("transition_k", []):
            ax.plot([row.length], [x], "_", color="crimson", ms=9, mew=1.2, zorder=6)
    if overlay is not None:
        for column in overlay.columns:
            y = column.k * overlay_k_scale
            for x in column.data.get("transition_length", []):
                ax.plot([x, x], [y - dk / 2, y + dk / 2], color="k", lw=1.5)
    n = int(diag.attrs["n"])
    spans = [(c.k, [(min(a, b), max(a, b)) for a, b, _, _ in _column_intervals(c.data, prefix)])
             for c in diag.columns for prefix in ("", "decompression_") if prefix + "length" in c.data]
    edges = np.array([piece for _, pieces in spans for piece in pieces])
    low, high = edges.min(), edges.max()
    diamonds = []
    if hard_spheres:
        for structure in STRUCTURES:
            if applicable(structure, n) and low <= hard_sphere_length(structure, n) <= high:
                colour = STRUCTURE_COLOURS[_HARD_SPHERE_LABEL[structure]]
                ax.plot(hard_sphere_length(structure, n), 0.0, "D", color=colour, mec="k", ms=7, clip_on=False,
                        zorder=3, gid=f"hard spheres: {structure}")
                if _HARD_SPHERE_LABEL[structure] not in diamonds:
                    diamonds.append(_HARD_SPHERE_LABEL[structure])
    ax.set_xlim(high, low)
    ax.set_ylim(min(0.0, ks.min() - dk / 2), ks.max() + dk / 2)
    hatched = _uncovered(spans, dk, ax.get_ylim(), (low, high))
    unit = "k/γ" if diag.attrs.get("model") == "mw" else "k/k_b"
    ax.set_xlabel("L / D")
    ax.set_ylabel(unit)
    ax.set_title(model_title(diag.attrs, k=False) + " — stability diagram")
    order = [label for label in STRUCTURE_COLOURS if label in seen]
    handles = [Patch(facecolor=STRUCTURE_COLOURS[lab], edgecolor="k", lw=0.5,
                     label=f"{lab} ({seen[lab]})" if seen[lab] else lab) for lab in order]
    if hatched:
        handles.append(Patch(facecolor=NOT_COMPUTED_COLOUR, edgecolor="0.55", hatch="///", lw=0.5,
                             label="not computed"))
    if diamonds:  # one entry, a diamond in the colour of each structure marked
        handles.append(tuple(plt.Line2D([], [], marker="D", ls="", color=STRUCTURE_COLOURS[lab], mec="k")
                             for lab in diamonds))
        labels_of = {len(handles) - 1: "hard spheres, k → 0 (Table A1):\n" + ", ".join(diamonds)}
    else:
        labels_of = {}
    if windows:
        handles.append(tuple(plt.Line2D([], [], ls="", **{**_window_style(lab), "ms": 5}) for lab in windows))
        labels_of[len(handles) - 1] = "located state narrower\nthan a step"
    handles += [plt.Line2D([], [], **{**_bifurcation_style(kind), "ms": 5}, label=f"{kind} (located bifurcation)")
                for kind in kinds]
    if coexisting:
        handles.append(Patch(facecolor="w", edgecolor="k", hatch="...", lw=0.5,
                             label="≥ 2 stable homogeneous structures\n(colour: the plain path's)"))
    if rows:
        handles.append(plt.Line2D([], [], marker="o", ls="", mfc="w", mec="k", ms=4,
                                  label="row: a sweep in k at fixed L\n(dot: its label; red tick: transition)"))
    if cycled:
        handles.append(plt.Line2D([], [], marker="|", ls="", color="k",
                                  label="decompression differs\n(strips: lower half compression,\nupper half decompression)"))
    if boundaries and len(boundaries.get("boundary_kind", ())):
        for i, kind in enumerate(boundaries["boundary_kind"]):
            mine = np.asarray(boundaries["boundary_curve"]) == i
            ax.plot(np.asarray(boundaries["boundary_length"])[mine], np.asarray(boundaries["boundary_k"])[mine],
                    color="k", lw=1.0, ls={"pitchfork": "-", "fold": "--"}.get(kind, ":"), zorder=5)
        ends = [j for j, name in enumerate(boundaries["boundary_end_name"]) if name != "k range"]
        ax.plot(np.asarray(boundaries["boundary_end_length"])[ends], np.asarray(boundaries["boundary_end_k"])[ends],
                "kx", ms=6, zorder=6)
        handles += [plt.Line2D([], [], color="k", lw=1.0, label="pitchfork curve"),
                    plt.Line2D([], [], color="k", lw=1.0, ls="--", label="fold curve"),
                    plt.Line2D([], [], color="k", lw=1.0, ls=":", label="contact-event curve"),
                    plt.Line2D([], [], color="k", marker="x", ls="", label="curve end (codim. 2, Newton)")]
    texts = [labels_of[i] if i in labels_of else h.get_label() for i, h in enumerate(handles)]
    ax.legend(handles, texts, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False,
              handler_map=_tuple_handler())
    return fig


def _uncovered(spans, dk, ylim, xlim):
    """Does any of the diagram's visible area show its hatched background?

    ``spans``: per drawn strip, ``(k, [(L_low, L_high), ...])`` — compression and decompression
    of a column each fill their half of the strip k ± dk/2.  True where a strip leaves part of
    ``xlim`` bare, or the strips leave part of ``ylim`` (k) bare (a requested k not computed, k
    below the first strip).
    """
    tol = 1e-9 * max(1.0, abs(xlim[1]))
    for _, pieces in spans:
        if min(a for a, _ in pieces) > xlim[0] + tol or max(b for _, b in pieces) < xlim[1] - tol:
            return True
    rows = sorted({k for k, _ in spans})
    reach = ylim[0]
    for k in rows:
        if k - dk / 2 > reach + 1e-9 * dk:
            return True
        reach = max(reach, k + dk / 2)
    return reach < ylim[1] - 1e-9 * dk


#: Colour of each local label (:data:`ase_bubbles.local_structure.LOCAL_LABELS`): the diagram's colours,
#: 2-2-0 in the colour of 2-2-0-B.
LOCAL_COLOURS = {label: STRUCTURE_COLOURS.get(label, STRUCTURE_COLOURS.get(label + "-B"))
                 for label in ("straight", "buckled", "zipper", "twisted zipper", "2-2-0", "3-2-1", "4-2-2",
                           "3-3-0", "inhomogeneous")}
#: Colour of the picture where there is no bubble (above the column, between the caps).
_EMPTY = "#404040"


def _local_map(data, dz):
    """Label codes on a (step, z) grid: each cell takes the bubble nearest in z; −1 outside the column."""
    from .local_structure import LOCAL_LABELS

    codes = {label: k for k, label in enumerate(LOCAL_LABELS)}
    z_all = np.asarray(data["positions"])[:, :, 2]
    edges = np.arange(0.0, z_all.max() + 0.5 + dz, dz)
    mid = 0.5 * (edges[1:] + edges[:-1])
    grid = np.full((len(z_all), len(mid)), -1, dtype=int)
    for s, (z, labels) in enumerate(zip(z_all, data["local_structure"])):
        order = np.argsort(z)
        zs = z[order]
        k = np.clip(np.searchsorted(zs, mid), 1, len(zs) - 1) if len(zs) > 1 else np.zeros(len(mid), int)
        if len(zs) > 1:
            k = np.where(np.abs(mid - zs[k - 1]) <= np.abs(mid - zs[k]), k - 1, k)
        inside = (mid >= zs[0] - 0.5) & (mid <= zs[-1] + 0.5)
        grid[s, inside] = [codes[str(lab)] for lab in np.asarray(labels)[order][k[inside]]]
    return edges, grid


def plot_local_structure(data, attrs, path, dz=0.05):
    """Structure against height: each bubble's local label (:mod:`ase_bubbles.local_structure`).

    For a sweep, a map of the local label against L (x, compression to the
    right) and the height z above the lower cap (y); each cell takes the label
    of the bubble nearest in z.  For one state (a relaxed scene), the same strip
    beside each bubble's distance from the axis and its number of contacts
    against z, coloured by label.

    Parameters
    ----------
    data, attrs : dict
        A sweep file's datasets and attributes (:func:`ase_bubbles.storage.read_sweep`),
        with ``local_structure`` and ``positions``.
    path : str
        Output PNG, written atomically.
    dz : float
        Height resolution of the map (D).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from .local_structure import LOCAL_LABELS

    if "local_structure" not in data:
        raise ValueError("no local_structure dataset (a file written before local structure was recorded): "
                         "re-run the sweep")
    cmap = ListedColormap([_EMPTY] + [LOCAL_COLOURS[label] for label in LOCAL_LABELS])
    length = np.asarray(data["length"], dtype=float)
    edges, grid = _local_map(data, dz)
    present = [lab for lab in LOCAL_LABELS if np.any(np.asarray(data["local_structure"]) == lab)]
    handles = [Patch(facecolor=LOCAL_COLOURS[lab], edgecolor="k", lw=0.5, label=lab) for lab in present]
    handles.append(Patch(facecolor=_EMPTY, edgecolor="k", lw=0.5, label="no bubble"))
    title = (f"{'Morse–Witten' if attrs.get('model') == 'mw' else 'soft spheres'}, N = {attrs.get('n', '')}: "
             "local structure")
    height = float(np.clip(0.06 * edges[-1], 4.5, 9.0))
    if len(length) > 1:
        fig, ax = plt.subplots(figsize=(9, height), constrained_layout=True)
        along, xlabel = along_parameter(data, attrs)  # a sweep in k: against k (z still up to each step's L)
        x = np.asarray(along["length"], dtype=float)
        order = np.argsort(x)
        lx = x[order]
        xedges = np.concatenate([[lx[0] - 0.5 * (lx[1] - lx[0])], 0.5 * (lx[1:] + lx[:-1]),
                                 [lx[-1] + 0.5 * (lx[-1] - lx[-2])]])
        ax.pcolormesh(xedges, edges, grid[order].T + 1, cmap=cmap, vmin=0, vmax=len(LOCAL_LABELS),
                      shading="flat", rasterized=True)
        spin_up = attrs.get("sweep_parameter", "L") == "k" and x[0] < x[-1]  # read in the order of the sweep
        ax.set_xlim(xedges[0], xedges[-1]) if spin_up else ax.set_xlim(xedges[-1], xedges[0])
        ax.set_xlabel(xlabel)
        ax.set_ylabel("height z / D")
        ax.set_title(title)
        ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    else:
        pos = np.asarray(data["positions"])[0]
        labels = np.asarray(data["local_structure"])[0]
        radius = np.linalg.norm(pos[:, :2] - np.asarray(attrs.get("axis", [0.0, 0.0]), dtype=float), axis=1)
        fig, (ax_s, ax_r, ax_c) = plt.subplots(1, 3, figsize=(8, height), sharey=True, constrained_layout=True,
                                               gridspec_kw={"width_ratios": [1, 3, 3]})
        ax_s.pcolormesh([0.0, 1.0], edges, grid.T + 1, cmap=cmap, vmin=0, vmax=len(LOCAL_LABELS),
                        shading="flat", rasterized=True)
        ax_s.set_xticks([])
        ax_s.set_ylabel("height z / D")
        ax_s.set_xlabel(f"L = {length[0]:.4g} D")
        colours = [LOCAL_COLOURS[str(lab)] for lab in labels]
        ax_r.scatter(radius, pos[:, 2], c=colours, s=10, edgecolors="k", linewidths=0.3)
        ax_r.set_xlabel("distance from the axis / D")
        ax_c.scatter(np.asarray(data["contacts"])[0], pos[:, 2], c=colours, s=10, edgecolors="k", linewidths=0.3)
        ax_c.set_xlabel("contacts (walls included)")
        ax_r.set_title(title)
        ax_c.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
        ax_s.set_ylim(edges[0], edges[-1])
    _save(fig, path, dpi=120)
    return path
