"""The refined output mesh (solver/refined.py): conforming, watertight, welded, within its budget."""
import numpy as np
import pytest

from scenes import Builder, camera, vertex_points
from solver import Settings, bake
from solver.refined import WELD_TOLERANCE, bake_meshes, weld


@pytest.fixture(scope="module")
def box_bake():
    """A closed box (n=2 quads a side, normals inward) lit by an emitter under its ceiling, a camera
    inside: the solver refines unevenly, so leaves of different depths meet (T-junctions)."""
    b = Builder()
    b.box((0, 0, 0), (1, 1, 1), n=2, rho=(0.6, 0.6, 0.6))
    b.grid((0.35, 0.35, 0.97), (0, 0.3, 0), (0.3, 0, 0), n=1, rho=(0, 0, 0), emit=(10.0, 10.0, 10.0))
    s = b.scene(detectors=[camera((0.5, 0.05, 0.6), (0.5, 1.0, 0.2), res=(48, 48), lens=20.0)])
    res = bake(s, vertex_points(s), Settings(use_importance=True, error_threshold=0.01, max_elements=2500))
    box = np.arange(48)  # 6 sides x 4 quads x 2 triangles, in Builder order
    return s, res, box


@pytest.fixture(scope="module")
def box_mesh(box_bake):
    s, res, box = box_bake
    return bake_meshes(res, [box], max_faces=4000, error_threshold=0.05, quantity="LIGHTING", inspect=True)


def edge_uses(faces):
    """Directed edges (E, 2) of all faces."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def test_closed_box_is_watertight_and_conforming(box_mesh):
    meshes, info = box_mesh
    m = meshes[0]
    assert info["t_junctions"] > 0, "the scene must exercise T-junctions, or the test proves nothing"
    assert m.level.max() >= 2
    d = edge_uses(m.faces)
    und, count = np.unique(np.sort(d, axis=1), axis=0, return_counts=True)
    # every edge shared by exactly two faces (no boundary, no non-manifold edge) ...
    assert count.min() == 2 and count.max() == 2, np.unique(count, return_counts=True)
    # ... traversed in opposite directions (consistently oriented)
    assert len(np.unique(d, axis=0)) == len(d)
    # a closed surface of genus 0
    assert len(m.positions) - len(und) + len(m.faces) == 2
    # no vertex lies inside any edge (geometric check, independent of the lattice names)
    a, b = m.positions[und[:, 0]], m.positions[und[:, 1]]
    for lo in range(0, len(und), 512):
        pa, pb = a[lo:lo + 512, None], b[lo:lo + 512, None]
        e = pb - pa
        t = np.einsum("evc,evc->ev", m.positions[None] - pa, e) / np.einsum("evc,evc->ev", e, e)
        off = np.linalg.norm(m.positions[None] - (pa + t[..., None] * e), axis=2)
        inside = (t > 1e-9) & (t < 1 - 1e-9) & (off < 1e-9)
        assert not inside.any(), "T-junction left in the mesh"


def test_vertices_welded_and_corners_map_back(box_bake, box_mesh):
    s, res, box = box_bake
    meshes, _ = box_mesh
    m = meshes[0]
    p = m.positions
    # no two vertices within the weld tolerance (1e-6 of the box's diagonal); 1e-6 itself is the
    # contract, far below the smallest element edge (1/2 / 2**8)
    d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    assert np.sqrt(d2.min()) > WELD_TOLERANCE * np.sqrt(3)
    # corner barycentrics in the input triangle give back the corner positions (float rounding only)
    tri = s.vertices[s.triangles[m.face_root]]
    back = np.einsum("fkj,fjc->fkc", m.corner_bary, tri)
    assert np.abs(back - p[m.faces]).max() < 1e-12
    # every face is counter-clockwise around its input triangle's normal
    n_in = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    f = p[m.faces]
    n_out = np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0])
    assert (np.einsum("fc,fc->f", n_in, n_out) > 0).all()
    # faces cover each input triangle exactly
    area = np.bincount(m.face_root, weights=0.5 * np.linalg.norm(n_out, axis=1), minlength=len(s.triangles))
    assert np.allclose(area[box], 0.125, rtol=1e-12)


def test_face_budget_respected_and_reported(box_bake, box_mesh):
    s, res, box = box_bake
    _, free = box_mesh
    assert not free["budget_reached"]
    cap = free["faces"] // 3  # below the solver's leaves: leaves merge back into their parents
    meshes, info = bake_meshes(res, [box], max_faces=cap, error_threshold=0.05, quantity="LIGHTING")
    assert info["budget_reached"] and info["coarsened"] > 0 and len(meshes[0].faces) <= cap
    # the coarsened mesh is still watertight
    und, count = np.unique(np.sort(edge_uses(meshes[0].faces), axis=1), axis=0, return_counts=True)
    assert (count == 2).all()
    # a budget below the input's triangles: the input triangles are output, and that is reported
    meshes, info = bake_meshes(res, [box], max_faces=10, error_threshold=0.05, quantity="LIGHTING")
    assert info["budget_reached"] and len(meshes[0].faces) == len(box)


def test_refinement_follows_the_gathered_error_and_importance(box_mesh):
    meshes, info = box_mesh
    m = meshes[0]
    assert info["output_splits"] > 0
    # importance: normalised to [0, 1]; the half in front of the camera (y > 0.5) is finer (in a
    # closed box every surface is reachable by reflection, so the difference is modest: 2.06
    # against 1.81 levels measured, area-weighted)
    assert 0 <= m.importance.min() and m.importance.max() == 1
    f = m.positions[m.faces]
    c = f.mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0]), axis=1)
    front, back = c[:, 1] > 0.5, c[:, 1] < 0.5
    assert np.average(m.level, weights=area * front) > np.average(m.level, weights=area * back)
    # refinement stopped where error x relative importance is within the threshold x the brightest
    # value (budget not reached; faces at the depth limit may exceed it). The rule also leaves an
    # element unprobed when its parent was within the threshold; here that never hides an error.
    assert not info["budget_reached"]
    rel = m.importance / info["importance_mean"]
    below = m.level < 8
    assert np.all(m.error[below] * rel[below] <= 0.05 * m.lighting.max() * (1 + 1e-9))


def test_weld_across_cell_boundaries():
    rng = np.random.default_rng(3)
    base = rng.random((200, 3))
    # copies a hair apart, some straddling the grid's cell boundaries (multiples of tol)
    tol = 1e-3
    base[:20] = np.round(base[:20] / tol) * tol
    jitter = base + rng.uniform(-1e-6, 1e-6, base.shape)
    lab = weld(np.concatenate([base, jitter]), tol)
    assert np.array_equal(lab[:200], np.arange(200))
    assert np.array_equal(lab[200:], np.arange(200))
