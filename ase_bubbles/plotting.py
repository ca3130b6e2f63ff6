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


def _column_intervals(data, prefix=""):
    """(L_a, L_b, label) pieces of one column, cut at the bisected transitions where known.

    ``prefix`` selects another sweep of the column (``'decompression_'``).
    """
    length, labels = np.asarray(data[prefix + "length"]), list(data[prefix + "structure"])
    cuts = 0.5 * (length[1:] + length[:-1])
    tl = np.asarray(data.get(prefix + "transition_length", []))
    tb = np.sort(np.asarray(data.get(prefix + "transition_bracket", np.zeros((0, 2)))).reshape(-1, 2), axis=1)
    for i in range(len(cuts)):
        lo, hi = sorted((length[i], length[i + 1]))
        inside = (tb[:, 1] <= hi + 1e-12) & (tb[:, 0] >= lo - 1e-12) if len(tl) else []
        if labels[i] != labels[i + 1] and np.any(inside):
            cuts[i] = tl[np.flatnonzero(inside)[0]]
    half = 0.5 * (length[1] - length[0]) if len(length) > 1 else 0.5
    edges = np.concatenate([[length[0] - half], cuts, [length[-1] + half]])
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
    cycled = coexisting = False
    for column in diag.columns:
        notations = dict(zip(column.data["structure"], column.data["notation"]))
        back = "decompression_length" in column.data
        cycled |= back
        # with a decompression: compression in the lower half of the strip, decompression in the upper
        for prefix, bottom, height in (("", -dk / 2, dk / 2 if back else dk), ("decompression_", 0.0, dk / 2)):
            if prefix and not back:
                continue
            for a, b, label in _column_intervals(column.data, prefix):
                ax.add_patch(Rectangle((min(a, b), column.k + bottom), abs(b - a), height,
                                       facecolor=STRUCTURE_COLOURS[label], edgecolor="none"))
                seen.setdefault(label, notations.get(label, ""))
        count = np.asarray(column.data.get("coexisting_count", []))
        if count.size:
            coexisting |= bool((count >= 2).any())
            length = np.asarray(column.data["length"])
            half = 0.5 * abs(length[1] - length[0]) if len(length) > 1 else 0.5
            for x in length[count >= 2]:
                ax.add_patch(Rectangle((x - half, column.k + (-dk / 2 if back else -dk / 2)), 2 * half,
                                       dk / 2 if back else dk, fill=False, hatch="...", edgecolor="k", lw=0))
        for x in column.data.get("hysteresis_length", []):
            ax.plot([x], [column.k], "|", color="k", ms=4, mew=0.8)
    if overlay is not None:
        for column in overlay.columns:
            y = column.k * overlay_k_scale
            for x in column.data.get("transition_length", []):
                ax.plot([x, x], [y - dk / 2, y + dk / 2], color="k", lw=1.5)
    n = int(diag.attrs["n"])
    lengths = np.concatenate([c.data["length"] for c in diag.columns]
                             + [c.data.get("decompression_length", np.zeros(0)) for c in diag.columns])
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
    if coexisting:
        handles.append(Patch(facecolor="w", edgecolor="k", hatch="...", lw=0.5,
                             label="≥ 2 stable homogeneous structures\n(colour: the plain path's)"))
    if cycled:
        handles.append(plt.Line2D([], [], marker="|", ls="", color="k",
                                  label="decompression differs\n(strips: lower half compression,\nupper half decompression)"))
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return path
