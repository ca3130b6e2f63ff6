"""Bubble shapes from the Morse–Witten theory, as triangle meshes.

The theory is linear, so the surface of a bubble with point forces f_c at
contacts in directions u_c is the superposition of the single-contact
displacement fields (Morse & Witten 1993; source paper §3.2, Figure 2):

    ρ(n̂) = R [1 − Σ_c f_c G(n̂·u_c)]                      (units R, forces γR)

replaced near each contact by a flat facet, the plane n̂·u_c ρ = R (1 + x_c)
where x_c is the contact's surface displacement from the contact solve.  G
diverges (logarithmically) towards the contact; to leading order the field
touches the facet plane tangentially at the angle θ_c with sin²θ_c = f/2π (the
facet radius of docs/theory.md: Validity), so the facet is the cone θ < θ_c, with θ_c
found as the closest approach of field and plane along the contact's own
profile (the other contacts' smooth background held at its value at u_c).

Lengths of the returned meshes are in D.  Files: :func:`write_meshes` by suffix — OBJ (no
dependency), VTU for ParaView, PLY and STL through meshio (the ``mesh`` extra).
"""

import os

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import ConvexHull

from .kernels.morse_witten import green_cos
from .units import RADIUS


def unit_sphere(resolution=2000):
    """A triangulated unit sphere: (V, 3) Fibonacci-lattice vertices and (F, 3) faces."""
    k = np.arange(resolution) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / resolution)
    azimuth = np.pi * (1.0 + 5**0.5) * k
    vertices = np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])
    faces = ConvexHull(vertices).simplices
    # orient every face outwards
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    inward = np.einsum("ij,ij->i", normals, vertices[faces].mean(axis=1)) < 0
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces


def facet_angles(directions, forces, offsets):
    """Facet half-angles θ_c (rad) of each contact: where the field meets the plane.

    Along the contact's own profile the field is 1 − f G(cos θ) − B with the
    background B = Σ_{c'≠c} f_c' G(u_c·u_c'), the plane (1 + x_c)/cos θ; θ_c
    maximises field − plane (their tangency, exact to leading order in f).
    """
    u = np.asarray(directions, dtype=float)
    forces = np.asarray(forces, dtype=float)
    g = green_cos(np.clip(u @ u.T, -1.0, 1.0))
    np.fill_diagonal(g, 0.0)
    background = g @ forces
    angles = np.zeros(len(forces))
    for c, (f, b, x) in enumerate(zip(forces, background, offsets)):
        if f <= 0:
            continue
        gap = lambda t, f=f, b=b, x=x: -(1.0 - f * green_cos(np.cos(t)) - b - (1.0 + x) / np.cos(t))
        top = min(1.2, 4.0 * np.sqrt(f / (2 * np.pi)) + 0.05)
        angles[c] = minimize_scalar(gap, bounds=(1e-9, top), method="bounded", options={"xatol": 1e-10}).x
    return angles


def surface_radius(normals, directions, forces, offsets):
    """Radius ρ(n̂) in R of a deformed bubble along unit ``normals`` (V, 3).

    Parameters
    ----------
    directions : (C, 3) unit vectors from the centre to the contacts
    forces : (C,) contact forces in γR
    offsets : (C,) surface displacements x_c (R) at the contacts: the facet
        plane lies at distance 1 + x_c from the centre along u_c.
    """
    normals = np.asarray(normals, dtype=float)
    if len(forces) == 0:
        return np.ones(len(normals))
    directions = np.asarray(directions, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    cos = np.clip(normals @ directions.T, -1.0, 1.0)  # (V, C)
    with np.errstate(invalid="ignore"):
        rho = 1.0 - (green_cos(cos) * forces).sum(axis=1)
    with np.errstate(divide="ignore"):
        plane = np.where(cos > 0, (1.0 + offsets) / cos, np.inf)
    rho = np.minimum(np.where(np.isfinite(rho), rho, np.inf), plane.min(axis=1))
    in_facet = cos > np.cos(facet_angles(directions, forces, offsets))
    on = in_facet.any(axis=1)
    return np.where(on, np.where(in_facet, plane, np.inf).min(axis=1), rho)


def bubble_mesh(centre, directions, forces, offsets, resolution=2000):
    """Triangle mesh of one bubble: vertices (V, 3) in D and faces (F, 3).

    ``centre`` in D; ``directions``, ``forces`` (γR) and ``offsets`` (R) as in
    :func:`surface_radius`.
    """
    sphere, faces = unit_sphere(resolution)
    rho = surface_radius(sphere, directions, forces, offsets)
    return np.asarray(centre, dtype=float) + RADIUS * rho[:, None] * sphere, faces


def vertex_normals(vertices, faces):
    """Outward unit normals (V, 3) at the vertices of a closed triangle mesh (faces oriented outwards):
    the sum of the adjacent faces' (b − a) × (c − a), i.e. their normals weighted by twice their area."""
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces)
    t = vertices[faces]
    area_normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    sums = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(sums, faces[:, corner], area_normals)
    return sums / np.linalg.norm(sums, axis=1, keepdims=True)


def write_obj(path, meshes):
    """Write meshes [(vertices, faces), ...] as one Wavefront OBJ, one object per bubble, with the
    vertex normals of :func:`vertex_normals` (lengths in D)."""
    from .storage import atomic_write

    with atomic_write(path) as tmp, open(tmp, "w") as out:
        out.write("# ase_bubbles Morse-Witten bubble shapes; lengths in bubble diameters D\n")
        base = 1
        for index, (vertices, faces) in enumerate(meshes):
            out.write(f"o bubble_{index}\n")
            out.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices)
            out.writelines(f"vn {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertex_normals(vertices, faces))
            out.writelines(f"f {a + base}//{a + base} {b + base}//{b + base} {c + base}//{c + base}\n"
                           for a, b, c in faces)
            base += len(vertices)
    return path


#: Mesh files by suffix: Wavefront OBJ by the hand-written :func:`write_obj` (no dependency); VTU
#: (ParaView), PLY and STL through meshio (the ``mesh`` extra, :func:`write_meshes`).
MESH_FORMATS = {".obj": "obj", ".vtu": "vtu", ".ply": "ply", ".stl": "stl"}


def mesh_format(path):
    """The format :func:`write_meshes` writes ``path`` in (from its suffix), checked before any work.

    Raises ``ValueError`` naming the suffix and the allowed ones, or saying how to install meshio if
    the format needs it and it is missing.
    """
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix not in MESH_FORMATS:
        raise ValueError(f"{os.fspath(path)!r}: a mesh file needs one of the suffixes {', '.join(MESH_FORMATS)}, "
                         + (f"got {suffix!r}" if suffix else "got none"))
    if MESH_FORMATS[suffix] != "obj":
        try:
            import meshio  # noqa: F401
        except ImportError:
            raise ValueError(f"writing {suffix} meshes needs meshio: pip install \"ase-bubbles[mesh]\" (or write .obj, "
                             "which needs nothing)") from None
    return MESH_FORMATS[suffix]


def write_meshes(path, meshes):
    """Write meshes [(vertices (V, 3) in D, faces (F, 3)), ...] as one file, the format by suffix.

    ``.obj``: :func:`write_obj` (one object per bubble).  ``.vtu`` (ParaView), ``.ply``, ``.stl``:
    through meshio (the ``mesh`` extra), one triangle surface of every bubble with the bubble's index
    as the point data ``bubble`` (VTU, PLY) and the cell data ``bubble`` (VTU; PLY and STL keep no
    cell data, STL no point data either), and the outward vertex normals of :func:`vertex_normals`
    (OBJ ``vn``, VTU ``normals``, PLY ``nx ny nz``; STL stores a normal per facet).  Written atomically; lengths in D.  Raises ``ValueError``
    (:func:`mesh_format`) before writing for a suffix of no mesh format, or without meshio.
    """
    kind = mesh_format(path)
    if kind == "obj":
        return write_obj(path, meshes)
    import meshio

    from .storage import atomic_write

    starts = np.cumsum([0] + [len(v) for v, _ in meshes])
    points = np.concatenate([np.asarray(v, dtype=float) for v, _ in meshes])
    cells = np.concatenate([np.asarray(f) + start for (_, f), start in zip(meshes, starts)]).astype(np.int32)
    per_point = np.repeat(np.arange(len(meshes), dtype=np.int32), np.diff(starts))
    per_cell = np.repeat(np.arange(len(meshes), dtype=np.int32), [len(f) for _, f in meshes])
    normals = np.concatenate([vertex_normals(v, f) for v, f in meshes])
    point_data = {"vtu": {"bubble": per_point, "normals": normals},
                  "ply": {"bubble": per_point, "nx": normals[:, 0], "ny": normals[:, 1], "nz": normals[:, 2]},
                  "stl": {}}[kind]  # STL: a normal per facet, computed by meshio
    mesh = meshio.Mesh(points, [("triangle", cells)], point_data=point_data,
                       cell_data={"bubble": [per_cell]} if kind == "vtu" else {})
    with atomic_write(path) as tmp:
        meshio.write(tmp, mesh, file_format=kind, **({"binary": True} if kind == "stl" else {}))
    return path


def plot_meshes(meshes, path=None, ax=None, cmap="tab20", elev=15, azim=-60, length=None, axis=None,
                scale=1.0):
    """Render bubble meshes with matplotlib, with the caps, a scale bar and L.

    Parameters
    ----------
    meshes : list of (vertices (V, 3), faces (F, 3))
        Triangle meshes in D (:func:`chain_meshes`), one colour per bubble.
    path : str, optional
        Save the picture here (PNG, atomically) and close it.
    ax : mpl_toolkits.mplot3d.Axes3D, optional
        Draw into these axes (e.g. one panel of a figure) instead of a new figure.
    cmap : str
        Matplotlib colour map of the bubbles.
    elev, azim : float
        Viewing angles in degrees.
    length : float, optional
        Cap separation L in D: the caps are drawn as translucent squares at
        z = 0 and z = L, and L is marked beside the chain.
    axis : (2,) array, optional
        (x, y) of the tube's axis in D (default: the centre of the meshes).
    scale : float
        Length of the scale bar in D (0 for none).

    Returns
    -------
    Axes3D
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = None
    if ax is None:
        fig = plt.figure(figsize=(3.5, 7))
        ax = fig.add_subplot(projection="3d")
    colours = plt.get_cmap(cmap)
    light = LightSource(azdeg=225, altdeg=45)
    allv = np.concatenate([v for v, _ in meshes])
    for index, (vertices, faces) in enumerate(meshes):
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-300
        shade = light.shade_normals(normals, fraction=0.9)
        base = np.array(colours(index % colours.N)[:3])
        ax.add_collection3d(Poly3DCollection(tri, facecolors=shade[:, None] * base, edgecolors="none"))
    low, high = allv.min(axis=0), allv.max(axis=0)
    if length is not None:
        low[2], high[2] = min(low[2], 0.0), max(high[2], float(length))
    cx, cy = (0.5 * (high + low)[:2] if axis is None else np.asarray(axis, dtype=float)[:2])
    reach = 0.5 * (allv[:, :2].max(axis=0) - allv[:, :2].min(axis=0)).max() + 0.35
    if length is not None:
        for name, z in (("cap at z = 0", 0.0), ("cap at z = L", float(length))):
            square = [[cx - reach, cy - reach, z], [cx + reach, cy - reach, z], [cx + reach, cy + reach, z],
                      [cx - reach, cy + reach, z]]
            ax.add_collection3d(Poly3DCollection([square], facecolors=(0.5, 0.5, 0.55, 0.25),
                                                 edgecolors=(0.2, 0.2, 0.2, 0.8), linewidths=0.8, label=name))
        x = cx + reach + 0.25
        ax.plot([x, x], [cy, cy], [0.0, float(length)], color="crimson", lw=1.2)
        for z in (0.0, float(length)):
            ax.plot([x - 0.12, x + 0.12], [cy, cy], [z, z], color="crimson", lw=1.2)
        ax.text(x + 0.15, cy, 0.5 * float(length), f"L = {float(length):.3g} D", color="crimson", fontsize=9,
                ha="left", va="center")
    if scale:
        x, y, z = cx - reach - 0.25, cy, low[2]
        ax.plot([x, x], [y, y], [z, z + scale], color="k", lw=2.5)
        ax.text(x - 0.1, y, z + 0.5 * scale, f"{scale:g} D", color="k", fontsize=9, ha="right", va="center")
    # limits fit the chain (tall and thin), with equal scales on the three axes
    span_xy = reach + 0.7
    z_low, z_high = low[2] - 0.1, high[2] + 0.1
    ax.set_xlim(cx - span_xy, cx + span_xy)
    ax.set_ylim(cy - span_xy, cy + span_xy)
    ax.set_zlim(z_low, z_high)
    ax.set_box_aspect((2 * span_xy, 2 * span_xy, z_high - z_low))
    ax.set_proj_type("ortho")  # the scale bar holds everywhere in the picture
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    if path is not None and fig is not None:
        from .storage import atomic_write

        with atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=150, format="png", bbox_inches="tight")
        plt.close(fig)
    return ax


def bubble_contacts(atoms, m):
    """Contact directions (C, 3), forces (C,) in γR and displacements (C,) in R of bubble ``m``.

    From the last calculation of the :class:`~ase_bubbles.calculators.MorseWitten`
    calculator on ``atoms``, in the form :func:`surface_radius` takes.
    """
    calc = atoms.calc
    if not hasattr(calc, "contact_geometry"):
        raise ValueError("bubble shapes need a MorseWitten calculator on atoms")
    geo = calc.contact_geometry(atoms)
    pairs = calc.results["contact_pairs"]
    forces = calc.results["contact_forces"] / (0.5 * calc.parameters.gamma)
    first, second = pairs[:, 0] == m, pairs[:, 1] == m
    return (np.concatenate([geo["directions"][first], -geo["directions"][second]]),
            np.concatenate([forces[first], forces[second]]),
            np.concatenate([geo["offsets"][first, 0], geo["offsets"][second, 1]]))


def chain_meshes(atoms, resolution=2000):
    """Meshes [(vertices (V, 3) in D, faces)] of every bubble of a Morse–Witten calculation.

    ``atoms`` with a :class:`~ase_bubbles.calculators.MorseWitten` calculator, or a frame read from a
    file (a sweep's .traj or HDF5 file, an ``ase.io.write`` .traj, their extxyz) whose single-point
    calculator or ``info`` names the calculator and its parameters: a copy of the frame then gets
    the calculator rebuilt (:func:`ase_bubbles.aseio.stored_calculator`), the frame is left as it is.
    ``resolution``: vertices per bubble.
    """
    if not hasattr(atoms.calc, "contact_geometry"):
        from .aseio import stored_calculator

        calc = stored_calculator(atoms)
        if calc is None or not hasattr(calc, "contact_geometry"):
            raise ValueError("bubble shapes need a MorseWitten calculator on atoms, or a frame that records one "
                             "(calculator name morse_witten and its parameters, or info['model'] = 'mw' and "
                             f"info['parameters']); this one records {getattr(atoms.calc, 'name', None)!r}")
        atoms = atoms.copy()
        atoms.calc = calc
    return [bubble_mesh(atoms.positions[m], *bubble_contacts(atoms, m), resolution) for m in range(len(atoms))]
