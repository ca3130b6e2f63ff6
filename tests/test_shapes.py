"""Bubble shapes: closed meshes, flat facets where the contact solve puts them, volume kept."""

import numpy as np
import pytest

from ase_bubbles.kernels.morse_witten import chain_indentation
from ase_bubbles.shapes import bubble_contacts, bubble_mesh, chain_meshes, facet_angles, surface_radius, unit_sphere, write_obj


def mesh_volume(vertices, faces):
    tri = vertices[faces]
    return np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0


def test_unit_sphere_is_closed_and_outward():
    v, f = unit_sphere(800)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()
    assert mesh_volume(v, f) == pytest.approx(4 * np.pi / 3, rel=1e-2)


def test_free_bubble_is_a_sphere_of_radius_half():
    v, f = bubble_mesh([1.0, 2.0, 3.0], np.zeros((0, 3)), np.zeros(0), np.zeros(0), resolution=500)
    np.testing.assert_allclose(np.linalg.norm(v - [1, 2, 3], axis=1), 0.5)


@pytest.mark.parametrize("force", [0.02, 0.1])
def test_two_antipodal_contacts(force):
    """A chain bubble: facets at 1 − Δ(f) (R) along ±z, the volume of the sphere to O(f²)."""
    u = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    x = -chain_indentation(force) * np.ones(2)
    v, f = bubble_mesh(np.zeros(3), u, force * np.ones(2), x, resolution=6000)
    r = 2 * v  # in R
    plane = 1 + x[0]
    assert r[:, 2].max() <= plane * (1 + 1e-12) and -r[:, 2].max() <= plane * (1 + 1e-12)
    on_facet = np.abs(r[:, 2] - plane) < 1e-12
    assert on_facet.sum() >= 3  # a flat facet, not a point
    # docs/theory.md: Validity: facet radius² ≈ f/2π (R = 1); the mesh resolves it to its spacing
    theta = facet_angles(u, force * np.ones(2), x)
    np.testing.assert_allclose(np.sin(theta), np.sqrt(force / (2 * np.pi)), rtol=0.25)
    spacing = np.sqrt(4 * np.pi / 6000)
    facet_radius = np.hypot(r[on_facet, 0], r[on_facet, 1]).max()
    # beyond θ_c the field can sit a hair outside the plane, which then still bounds it
    assert np.sin(theta[0]) - spacing < facet_radius < np.sin(theta[0]) + spacing
    # the surface is continuous at the facet rim (field and plane meet tangentially)
    rim = np.array([[np.sin(theta[0] * s), 0, np.cos(theta[0] * s)] for s in (0.999, 1.001)])
    inner, outer = surface_radius(rim, u, force * np.ones(2), x)
    assert abs(inner - outer) < 1e-3 * force
    sphere = mesh_volume(*unit_sphere(6000))
    assert abs(mesh_volume(r, f) / sphere - 1) < 0.3 * force**2 + 1e-4
    # squeezed along z, the bubble bulges at the equator by −2 f G(π/2) = 2f/8π
    rho = surface_radius(np.array([[1.0, 0, 0]]), u, force * np.ones(2), x)
    np.testing.assert_allclose(rho, 1 + 2 * force / (8 * np.pi), rtol=1e-12)


def test_write_obj(tmp_path):
    meshes = [bubble_mesh([0, 0, z], np.zeros((0, 3)), np.zeros(0), np.zeros(0), resolution=200) for z in (0.5, 1.5)]
    path = write_obj(str(tmp_path / "b.obj"), meshes)
    text = open(path).read().splitlines()
    assert sum(line.startswith("o ") for line in text) == 2
    assert sum(line.startswith("v ") for line in text) == 400
    assert sum(line.startswith("vn ") for line in text) == 400
    corners = [[c.split("//") for c in line.split()[1:]] for line in text if line.startswith("f ")]
    assert all(v == n for face in corners for v, n in face)   # each vertex with its own normal
    faces = [[int(v) for v, _ in face] for face in corners]
    assert min(map(min, faces)) == 1 and max(map(max, faces)) == 400


def test_chain_meshes_touch_at_the_solved_contact_points():
    from ase_bubbles.calculators import MorseWitten
    from ase_bubbles.chain import make_chain

    atoms = make_chain(3, length=2.8)
    atoms.positions[:, 2] = [0.47, 1.4, 2.33]
    atoms.positions[1, 0] += 0.05
    atoms.calc = MorseWitten()
    atoms.get_forces()
    meshes = chain_meshes(atoms, resolution=3000)
    geo = atoms.calc.contact_geometry()
    pairs = atoms.calc.results["contact_pairs"]
    for (m, i), point, u in zip(pairs, geo["points"], geo["directions"]):
        # along the contact direction, bubble m's surface reaches the contact point
        rho = surface_radius(u[None, :], *bubble_contacts(atoms, m))
        np.testing.assert_allclose(atoms.positions[m] + 0.5 * rho[0] * u, point, atol=1e-12)
        if i >= 0:
            rho_i = surface_radius(-u[None, :], *bubble_contacts(atoms, i))
            np.testing.assert_allclose(atoms.positions[i] - 0.5 * rho_i[0] * u, point, atol=1e-12)
    # caps: no vertex beyond them
    z = np.concatenate([v[:, 2] for v, _ in meshes])
    assert z.min() >= -1e-12 and z.max() <= atoms.cell[2, 2] + 1e-12


def test_shapes_picture_shows_the_caps_a_scale_bar_and_L(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ase_bubbles.shapes import plot_meshes, unit_sphere

    vertices, faces = unit_sphere(200)
    meshes = [(0.5 * vertices + [1.5, 1.5, 0.5 + z], faces) for z in range(3)]  # three touching spheres
    ax = plot_meshes(meshes, length=3.0, axis=(1.5, 1.5))
    texts = [t.get_text() for t in ax.texts]
    assert "L = 3 D" in texts and "1 D" in texts
    caps = [c.get_label() for c in ax.collections if isinstance(c, Poly3DCollection)]
    assert caps.count("cap at z = 0") == 1 and caps.count("cap at z = L") == 1
    # the scale bar is 1 D long in z, the L marker spans the caps from z = 0 to z = L
    bars = {tuple(np.round(np.sort(line.get_data_3d()[2])[[0, -1]], 9)) for line in ax.get_lines()}
    assert (0.0, 3.0) in bars and (0.0, 1.0) in bars
    plt.close(ax.figure)
    plot_meshes(meshes, str(tmp_path / "m.png"), length=3.0)
    assert (tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"


def test_chain_meshes_of_file_frames_rebuild_the_recorded_calculator(tmp_path):
    """A frame of a sweep's .traj or HDF5 file, and of ase.io.write's .traj, carries the calculator's name
    and parameters: its meshes are those of the live calculation at the same positions (non-default
    gamma and forces, so that defaults would show)."""
    import ase.io

    from ase_bubbles import make_system, sweep
    from ase_bubbles.calculators import MorseWitten

    atoms = make_system("mw", 3, 0.4, gamma=1.5, forces="gradient")
    sweep(atoms, to=2.8, step=0.1, h5=str(tmp_path / "m.h5"), traj=str(tmp_path / "m.traj"), progress=False,
          transition_tol=None)
    ase.io.write(str(tmp_path / "w.traj"), atoms)
    live = atoms.copy()
    live.calc = MorseWitten(gamma=1.5, forces="gradient")
    expected = chain_meshes(live, resolution=500)
    for name in ("m.traj", "m.h5", "w.traj"):
        frame = ase.io.read(str(tmp_path / name), -1)
        before = frame.calc
        meshes = chain_meshes(frame, resolution=500)
        assert frame.calc is before                              # the frame itself is left as it was
        for (v, f), (v0, f0) in zip(meshes, expected):
            np.testing.assert_array_equal(f, f0)
            np.testing.assert_allclose(v, v0, rtol=0, atol=1e-12, err_msg=name)
    frame = ase.io.read(str(tmp_path / "m.traj"), -1)
    del frame.info["model"]
    frame.calc = None
    with pytest.raises(ValueError, match="need a MorseWitten calculator on atoms, or a frame that records one"):
        chain_meshes(frame)
