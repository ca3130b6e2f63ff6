"""Pictures of a sweep: cap force and contact numbers against the cap separation.

Units: L in D; forces in k_b·D or γD (as recorded in the file's ``units_force``).
"""

import os

import numpy as np

from .storage import atomic_write


def plot_sweep(data, attrs, path):
    """Write a two-panel PNG: cap force vs L, and contacts per bubble vs L.

    Parameters
    ----------
    data, attrs : dict
        As returned by :func:`ase_bubbles.storage.read_sweep` (or a
        :class:`~ase_bubbles.sweep.SweepResult`'s ``data`` and ``attrs``).
    path : str
        Output image; written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    length = data["length"]
    contacts = data["contacts"]
    fig, (ax_f, ax_c) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True, constrained_layout=True)
    ax_f.plot(length, data["cap_force"].mean(axis=1), color="k", lw=1.2)
    bad = ~data["converged"].astype(bool)
    if bad.any():
        ax_f.plot(length[bad], data["cap_force"].mean(axis=1)[bad], "rx", label="not converged")
        ax_f.legend()
    ax_f.set_ylabel(f"cap force [{attrs.get('units_force', '')}]")
    ax_f.set_title(f"{attrs.get('model', '')} N = {attrs.get('n', '')}, k = {float(attrs.get('k', 0)):g}")
    order = np.argsort(length)
    edges = np.concatenate([[length[order][0]], 0.5 * (length[order][1:] + length[order][:-1]), [length[order][-1]]])
    mesh = ax_c.pcolormesh(edges, np.arange(contacts.shape[1] + 1) - 0.5, contacts[order].T,
                           cmap="viridis", vmin=0, vmax=max(int(contacts.max()), 1), shading="flat")
    fig.colorbar(mesh, ax=ax_c, label="contacts (caps included)")
    ax_c.set_ylabel("bubble (by index)")
    ax_c.set_xlabel("L / D")
    ax_c.invert_xaxis()
    root, ext = os.path.splitext(path)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=120, format=(ext[1:] or "png"))
    plt.close(fig)
    return path


#: Colours of the named structures in a diagram (the paper colours the homogeneous ones;
#: 'inhomogeneous' stays white).  Keys are :data:`ase_bubbles.structures.LABELS`.
STRUCTURE_COLOURS = {
    "straight": "#d9d9d9", "buckled": "#bdbdbd", "doublet": "#fdd0a2", "zipper": "#fd8d3c",
    "twisted zipper": "#a63603", "2-2-0-A": "#9ecae1", "2-2-0-B": "#3182bd", "3-2-1": "#a1d99b",
    "3-2-1-B": "#31a354", "4-2-2": "#bcbddc", "3-3-0": "#756bb1", "inhomogeneous": "#ffffff",
}
#: Table A1 structure -> the classifier label whose colour its hard-sphere marker takes.
_HARD_SPHERE_LABEL = {"doublet": "doublet", "zipper_end_corrected": "zipper", "zipper": "zipper",
                      "2-2-0-A": "2-2-0-A", "3-2-1": "3-2-1", "2-2-0-B": "2-2-0-B", "3-3-0": "3-3-0",
                      "4-2-2": "4-2-2"}


def _column_intervals(data):
    """(L_high, L_low, label) pieces of one column, cut at the bisected transitions where known."""
    length, labels = np.asarray(data["length"]), list(data["structure"])
    cuts = 0.5 * (length[1:] + length[:-1])
    tl = np.asarray(data.get("transition_length", []))
    tb = np.asarray(data.get("transition_bracket", np.zeros((0, 2)))).reshape(-1, 2)
    for i in range(len(cuts)):
        inside = (tb[:, 0] <= length[i] + 1e-12) & (tb[:, 1] >= length[i + 1] - 1e-12) if len(tl) else []
        if labels[i] != labels[i + 1] and np.any(inside):
            cuts[i] = tl[np.flatnonzero(inside)[0]]
    half = 0.5 * abs(length[1] - length[0]) if len(length) > 1 else 0.5
    edges = np.concatenate([[length[0] + half], cuts, [length[-1] - half]])
    return [(edges[i], edges[i + 1], labels[i]) for i in range(len(labels))]


def plot_diagram(diag, path, hard_spheres=True, overlay=None, overlay_k_scale=0.5):
    """The paper's Figure 3: structure against L/D (x) and the trap ratio (y).

    Parameters
    ----------
    diag : ase_bubbles.diagram.Diagram
        Columns with a ``structure`` label per step.
    path : str
        Output PNG (written atomically).
    hard_spheres : bool
        Mark the hard-sphere lengths of Table A1 (k → 0) as diamonds at k = 0.
    overlay : Diagram, optional
        A second diagram (e.g. soft spheres) whose transitions are drawn as black
        lines, its k multiplied by ``overlay_k_scale`` (0.5 maps k/k_b to k/γ with the
        paper's k_b = γ/2).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Rectangle

    from .hardspheres import STRUCTURES, applicable, hard_sphere_length

    ks = diag.ks
    dk = np.diff(ks).min() if len(ks) > 1 else max(ks[0], 0.1)
    fig, ax = plt.subplots(figsize=(9, 5.5), constrained_layout=True)
    seen = {}
    for column in diag.columns:
        notations = dict(zip(column.data["structure"], column.data["notation"]))
        for high, low, label in _column_intervals(column.data):
            ax.add_patch(Rectangle((low, column.k - dk / 2), high - low, dk, facecolor=STRUCTURE_COLOURS[label],
                                   edgecolor="none"))
            seen.setdefault(label, notations.get(label, ""))
    if overlay is not None:
        for column in overlay.columns:
            y = column.k * overlay_k_scale
            for x in column.data.get("transition_length", []):
                ax.plot([x, x], [y - dk / 2, y + dk / 2], color="k", lw=1.5)
    n = int(diag.attrs["n"])
    lengths = np.concatenate([c.data["length"] for c in diag.columns])
    low, high = lengths.min(), lengths.max()
    if hard_spheres:
        for structure in STRUCTURES:
            if applicable(structure, n) and low <= hard_sphere_length(structure, n) <= high:
                colour = STRUCTURE_COLOURS[_HARD_SPHERE_LABEL[structure]]
                ax.plot(hard_sphere_length(structure, n), 0.0, "D", color=colour, mec="k", ms=7, clip_on=False)
    ax.set_xlim(high, low)
    ax.set_ylim(min(0.0, ks.min() - dk / 2), ks.max() + dk / 2)
    unit = "k/γ" if diag.attrs.get("model") == "mw" else "k/k_b"
    ax.set_xlabel("L / D")
    ax.set_ylabel(unit)
    ax.set_title(f"{'Morse–Witten' if diag.attrs.get('model') == 'mw' else 'soft spheres'}, N = {n}")
    order = [label for label in STRUCTURE_COLOURS if label in seen]
    handles = [Patch(facecolor=STRUCTURE_COLOURS[lab], edgecolor="k", lw=0.5,
                     label=f"{lab} ({seen[lab]})" if seen[lab] else lab) for lab in order]
    if hard_spheres:
        handles.append(plt.Line2D([], [], marker="D", ls="", color="w", mec="k", label="hard spheres (Table A1)"))
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return path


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
        order = np.argsort(length)
        lx = length[order]
        xedges = np.concatenate([[lx[0] - 0.5 * (lx[1] - lx[0])], 0.5 * (lx[1:] + lx[:-1]),
                                 [lx[-1] + 0.5 * (lx[-1] - lx[-2])]])
        ax.pcolormesh(xedges, edges, grid[order].T + 1, cmap=cmap, vmin=0, vmax=len(LOCAL_LABELS),
                      shading="flat", rasterized=True)
        ax.set_xlim(xedges[-1], xedges[0])
        ax.set_xlabel("L / D")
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
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path
