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
