"""Bubble meshes in files: VTU, PLY and STL through meshio (the ``mesh`` extra), OBJ by hand — each
written and read back with meshio, against the meshes and a volume computed without the file."""

import os
import sys

import numpy as np
import pytest

from ase_bubbles.shapes import MESH_FORMATS, bubble_mesh, chain_meshes, mesh_format, write_meshes

#: Coordinate accuracy of each file: binary float64 (VTU, PLY), float32 (STL), 6 decimals (OBJ), in D.
ACCURACY = {"vtu": 0.0, "ply": 0.0, "stl": 5e-7 * 3, "obj": 5e-7}


def signed_volume(points, triangles):
    """Divergence theorem: V = ∮ x·n dA / 3 = Σ a·(b × c) / 6 over the (outward) triangles (D³)."""
    t = points[triangles]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()) / 6.0


@pytest.fixture(scope="module")
def chain():
    """Three squeezed Morse–Witten bubbles (flat facets at four contacts) and a free one beside them:
    their meshes and centres."""
    import warnings

    from ase_bubbles.calculators import MorseWitten
    from ase_bubbles.chain import make_chain

    atoms = make_chain(3, length=2.8)
    atoms.positions[:, 2] = [0.47, 1.4, 2.33]
    atoms.positions[1, 0] += 0.05
    atoms.calc = MorseWitten()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        atoms.get_forces()
    assert (atoms.calc.results["contact_forces"] > 0.05).all()   # deformed, not spheres
    centres = np.vstack([atoms.positions, [3.0, 0.0, 1.0]])
    meshes = chain_meshes(atoms, resolution=700) + [bubble_mesh(centres[3], np.zeros((0, 3)), np.zeros(0),
                                                                np.zeros(0), resolution=500)]
    return meshes, centres


def own_volume(vertices, faces, centre):
    """A bubble's volume without the file: the tetrahedra from its centre to each face, every one of
    them positive (the surface is star-shaped about the centre and faces outwards)."""
    t = vertices[faces] - centre
    tetra = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    assert (tetra > 0).all()
    return tetra.sum()


@pytest.mark.parametrize("suffix", sorted(MESH_FORMATS))
def test_a_mesh_file_read_back_is_the_meshes_closed_with_their_volume(suffix, chain, tmp_path):
    meshio = pytest.importorskip("meshio")
    meshes, centres = chain
    path = write_meshes(str(tmp_path / f"bubbles{suffix}"), meshes)
    read = meshio.read(path)
    points, (block,) = read.points.astype(float), read.cells
    triangles = block.data
    assert block.type == "triangle"
    assert len(points) == sum(len(v) for v, _ in meshes)                     # same vertex count
    expected = np.concatenate([v[f] for v, f in meshes])                      # every triangle's vertices
    np.testing.assert_allclose(points[triangles], expected, rtol=0, atol=ACCURACY[MESH_FORMATS[suffix]])
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()                                                # closed: each edge in two triangles
    volumes = np.array([own_volume(v, f, c) for (v, f), c in zip(meshes, centres)])
    assert signed_volume(points, triangles) == pytest.approx(volumes.sum(), rel=1e-5)
    # the free bubble: its mesh is the convex hull of its vertices (scipy), inscribed in the sphere of
    # radius 1/2 (500 vertices: 2 % below its volume at most)
    from scipy.spatial import ConvexHull

    assert volumes[3] == pytest.approx(ConvexHull(meshes[3][0]).volume, rel=1e-12)
    assert 0.98 < volumes[3] / (np.pi / 6) < 1.0
    if MESH_FORMATS[suffix] in ("vtu", "ply"):                                # per-bubble data
        per_point = read.point_data["bubble"]
        np.testing.assert_array_equal(per_point, np.repeat(np.arange(4), [len(v) for v, _ in meshes]))
        owner = per_point[triangles]
        assert (owner == owner[:, :1]).all()                                  # no triangle spans two bubbles
        if MESH_FORMATS[suffix] == "vtu":
            np.testing.assert_array_equal(read.cell_data["bubble"][0], owner[:, 0])
        for b, volume in enumerate(volumes):
            assert signed_volume(points, triangles[owner[:, 0] == b]) == pytest.approx(volume, rel=1e-5)


def test_a_suffix_of_no_mesh_format_is_refused_naming_it_and_the_allowed_ones(tmp_path):
    for name, got in (("bubbles.gltf", "got '.gltf'"), ("bubbles", "got none")):
        allowed = r"\.obj, \.vtu, \.ply, \.stl"
        with pytest.raises(ValueError, match=rf"a mesh file needs one of the suffixes {allowed}, {got}"):
            write_meshes(str(tmp_path / name), [])
    assert os.listdir(tmp_path) == []


def test_without_meshio_the_error_says_how_to_install_it_and_obj_still_works(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "meshio", None)                           # as if not installed
    meshes = [bubble_mesh([0, 0, 0.5], np.zeros((0, 3)), np.zeros(0), np.zeros(0), resolution=100)]
    for suffix in (".vtu", ".ply", ".stl"):
        with pytest.raises(ValueError, match=r'writing \.\w+ meshes needs meshio: pip install "ase-bubbles\[mesh\]"'):
            write_meshes(str(tmp_path / f"b{suffix}"), meshes)
    assert os.listdir(tmp_path) == []                                        # refused before writing
    assert mesh_format("b.OBJ") == "obj"
    write_meshes(str(tmp_path / "b.obj"), meshes)
    assert (tmp_path / "b.obj").read_text().count("\nv ") == 100


@pytest.mark.parametrize("suffix", [".obj", ".vtu", ".ply"])
def test_a_mesh_file_carries_outward_unit_vertex_normals(suffix, chain, tmp_path):
    """The normals read back are unit vectors pointing out of their bubble; on the free (spherical) bubble
    they are the radial direction (v − c)/|v − c| to the mesh's resolution (independent of the faces)."""
    meshio = pytest.importorskip("meshio")
    meshes, centres = chain
    read = meshio.read(write_meshes(str(tmp_path / f"bubbles{suffix}"), meshes))
    data = read.point_data
    normals = {".obj": lambda: data["obj:vn"], ".vtu": lambda: data["normals"],
               ".ply": lambda: np.column_stack([data["nx"], data["ny"], data["nz"]])}[suffix]()
    normals = np.asarray(normals, dtype=float)
    assert np.abs(np.linalg.norm(normals, axis=1) - 1.0).max() < 1e-5
    starts = np.cumsum([0] + [len(v) for v, _ in meshes])
    for (vertices, _), centre, a, b in zip(meshes, centres, starts[:-1], starts[1:]):
        assert (np.einsum("ij,ij->i", normals[a:b], vertices - centre) > 0).all()
    radial = meshes[-1][0] - centres[-1]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", normals[starts[-2]:], radial), -1.0, 1.0))
    assert angle.max() < 0.05   # 500 vertices: edges ~0.16 rad apart
