"""Stiff, extreme, degenerate and broken scenes (issue 6): each bakes correctly or fails clearly.

Every scene is generated here. Unless a test needs accuracy the solver runs view-independent at
error 0.01 so the whole file stays within a few seconds; each tolerance says why it is what it is.
The furnace (rho 0.5 ... 0.999, iteration counts) and clamping rho >= 1 live in test_solve.py.
"""
import numpy as np
import pytest

from scenes import Builder, camera, centroid_points
from solver import BakePoints, Scene, SceneError, Settings, bake, budget
from solver.scene import AreaLight, PointLight
from solver.formfactor import point_polygon

# ε 0.004: on the lit room's one-quad floor, bakes at 0.01 stop after 4 or 5 rounds by seed and
# a corner point moves 4 % between the two; at 0.004 two seeds differ by 1.2 % at worst (8 seeds)
QUICK = dict(use_importance=False, error_threshold=0.004)
UP = np.array([0, 0, 1.0])


class Polys:
    """Arbitrary polygons (any vertex count, any positions) with per-face reflectance/emission."""

    def __init__(self):
        self.verts, self.loops, self.rho, self.emit = [], [], [], []

    def add(self, corners, rho=0.5, emit=0.0):
        start = len(self.verts)
        self.verts += [tuple(map(float, c)) for c in corners]
        self.loops.append(list(range(start, start + len(corners))))
        self.rho.append((rho,) * 3)
        self.emit.append((emit,) * 3)
        return self

    def builder(self, b: Builder):
        """Add a Builder's quads (its own vertices, so faces keep not sharing vertices)."""
        verts, faces = np.concatenate(b.verts), np.concatenate(b.faces)
        for f, r, e in zip(faces, b.rho, b.emit):
            self.add(verts[f], r[0], e[0])
        return self

    def scene(self, **kw):
        total = np.array([len(l) for l in self.loops])
        start = np.concatenate([[0], np.cumsum(total)[:-1]])
        return Scene.from_polygons(np.array(self.verts), start, total, np.concatenate(self.loops),
                                   np.array(self.rho), np.array(self.emit), **kw)


def lit_room(n=2, rho=0.6, lamp=5.0, scale=1.0, gap=0.2):
    """A closed unit room (walls of n x n quads, inward) with a 0.3 m square lamp facing down."""
    b = Builder().box((0, 0, 0), (scale, scale, scale), n=n, rho=(rho,) * 3)
    b.grid(np.array([0.35, 0.35, 1 - gap]) * scale, (0, 0.3 * scale, 0), (0.3 * scale, 0, 0), n=1,
           rho=(0, 0, 0), emit=(lamp,) * 3)
    return b


def floor_points(xy, z=0.0, tri=0):
    """Bake points on a floor facing up at the given (x, y)."""
    xy = np.asarray(xy, float)
    return BakePoints(np.column_stack([xy, np.full(len(xy), z)]), np.tile(UP, (len(xy), 1)),
                      np.full(len(xy), tri))


def room_floor_scene(floor_polys, rho=0.6, lamp=5.0):
    """The lit room with its floor replaced by ``floor_polys`` (a list of corner lists)."""
    p = Polys()
    b = lit_room(n=1, rho=rho, lamp=lamp)
    verts, faces = np.concatenate(b.verts), np.concatenate(b.faces)
    for k, (f, r, e) in enumerate(zip(faces, b.rho, b.emit)):
        if k == 0:  # the box's first face is the floor (z = 0)
            continue
        p.add(verts[f], r[0], e[0])
    first = len(p.loops)
    for corners in floor_polys:
        p.add(corners, rho)
    s = p.scene()
    return s, np.flatnonzero(s.triangle_face >= first)


def probe(scene, xy, floor_tris, settings=QUICK, seed=0, on_event=None):
    """Lighting at floor points above (x, y), each on the floor triangle under it, with its normal."""
    t = scene.vertices[scene.triangles[floor_tris]]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    xy = np.asarray(xy, float)
    pos, nrm, tri = np.zeros((len(xy), 3)), np.zeros((len(xy), 3)), np.zeros(len(xy), np.int64)
    for k, q in enumerate(xy):
        bary = _bary(t, q)
        k_t = np.flatnonzero((bary >= -1e-9).all(axis=1))[0]
        pos[k], nrm[k], tri[k] = bary[k_t] @ t[k_t], n[k_t], floor_tris[k_t]
    r = bake(scene, BakePoints(pos, nrm, tri), Settings(**{**settings, "seed": seed}), on_event=on_event)
    return r.lighting[:, 0], r


def _bary(t, q):
    """(T, 3) barycentric coordinates of the point (x, y) in the triangles t projected onto z = 0."""
    e1, e2, d = t[:, 1, :2] - t[:, 0, :2], t[:, 2, :2] - t[:, 0, :2], q[None, :2] - t[:, 0, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    det = np.where(np.abs(det) > 0, det, np.inf)
    u = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
    v = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
    return np.column_stack([1 - u - v, u, v])


GRID_XY = np.array([(x, y) for x in (0.1, 0.3, 0.5, 0.7, 0.9) for y in (0.1, 0.3, 0.5, 0.7, 0.9)])
FLOOR = [[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]]


@pytest.fixture(scope="module")
def plain_floor():
    """Lighting at GRID_XY (and the T-junction probe line) on the room's plain one-quad floor."""
    s, ft = room_floor_scene(FLOOR)
    return {"grid": probe(s, GRID_XY, ft)[0], "line": probe(s, LINE_XY, ft)[0]}


LINE_XY = np.column_stack([np.linspace(0.05, 0.95, 19), np.full(19, 0.5)])


# -- stiff -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("rho", [0.9, 0.99, 0.999])
def test_stiff_enclosure_lit_by_one_patch(rho, record_property):
    """A closed box of reflectance rho lit by one emitting quarter of its floor (unlike the uniform
    furnace, where Jacobi-preconditioned CG is exact in one step, the solve has to work): no
    light escapes, so the total radiosity power is exactly the emitted power / (1 - rho), within
    0.1 % (the furnace's bar) on the solved hierarchy (measured: 1.000000 since the symmetric closure;
    +0.35 % at 0.99 and 0.999 before it). Every baked value is finite and positive,
    and within 30 (1 - rho) of the walls' mean: the direct light (at most the lamp's radiance)
    is that small a part of a mean radiance of (1/24) / (1 - rho) when the lamp is 1/24 of the box."""
    import time

    b = Builder()
    b.box((0, 0, 0), (1, 1, 1), n=2, rho=(rho,) * 3)
    b.emit[0] = (1.0, 1.0, 1.0)  # the first floor quad emits (radiance 1, both sides)
    s = b.scene()
    t0 = time.perf_counter()
    r = bake(s, centroid_points(s), Settings(**QUICK))
    seconds = time.perf_counter() - t0
    sol = r.solution
    t = sol.transport
    emit = sol.emit_all[np.flatnonzero(sol.to_kept >= 0)][sol.hierarchy.root[t.leaves]][:, 0]
    lamp = np.pi * np.repeat(emit, 2) * t.area_leaf  # each side of the lamp emits pi E A
    emitted = float(lamp.sum()) / 2  # the inner side's, into the room
    # nothing outside the box is lit, so the outer sides' radiosity is their own emission: the room
    # holds all the radiosity power but the lamp's outer side
    total = float((sol.b[:, 0] * t.area_leaf).sum()) - emitted
    iters = [it["cg_iterations"] for it in r.report["iterations"]]
    msg = f"rho={rho}: CG iterations per round {iters}, {seconds:.2f} s"
    record_property("stiff", msg)
    print(msg, f"power ratio {total / (emitted / (1 - rho)):.6f}")
    assert abs(total / (emitted / (1 - rho)) - 1) < 1e-3
    c = r.combined[:, 0]
    walls = s.emission[:, 0] == 0
    assert np.all(np.isfinite(r.combined)) and c.min() > 0
    assert np.abs(c[walls] / c[walls].mean() - 1).max() < 30 * (1 - rho)


# -- scale ---------------------------------------------------------------------------------------

def test_scale_invariance_is_exact_for_power_of_two_scales():
    """Offsets, epsilons and thresholds are relative to the scene: scaling by 2^-10 and 2^13
    (exact in floating point, so any absolute constant would show) changes no baked value
    beyond 1e-9 relative. Radiance does not depend on the scale of the scene."""
    ref = None
    for scale in (1.0, 2.0 ** -10, 2.0 ** 13):
        s = lit_room(scale=scale).scene()
        c = bake(s, centroid_points(s), Settings(**QUICK)).combined
        if ref is None:
            ref = c
        np.testing.assert_allclose(c, ref, rtol=1e-9, err_msg=f"scale {scale}")


def lit_room_with_lights(scale):
    """The lit room plus a soft point light, a disk area light and a camera, all at ``scale``
    (powers in W grow with scale^2 so that irradiance stays the same)."""
    area_axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    lights = [PointLight(np.array([0.7, 0.6, 0.6]) * scale, np.full(3, 3.0) * scale ** 2, radius=0.05 * scale),
              AreaLight(np.array([0.3, 0.7, 0.95]) * scale, area_axes, np.full(3, 2.0) * scale ** 2, "DISK",
                        0.2 * scale, 0.2 * scale)]
    cam = camera(np.array([0.9, 0.1, 0.5]) * scale, np.array([0.2, 0.8, 0.3]) * scale, res=(48, 48), lens=20.0)
    return lit_room(scale=scale).scene(lights=lights, detectors=[cam])


def test_scale_invariance_millimetre_and_ten_kilometre():
    """The same room at 1e-3 m, 1.001 m and 1e4 m: baked radiance per point within 0.5 % (the
    issue's bar). The solver works in the scene's own snapped frame (solver.frame), so the
    scaled scenes solve bit for bit alike: 1e-9 here leaves room for float rounding only.
    Before the frame, the rounding that scaling leaves flipped refinement choices among links
    whose errors tie by symmetry: 1.2 % per point at 1e-3 m."""
    for make, settings in ((lambda k: lit_room(scale=k).scene(), Settings(**QUICK)),
                           (lit_room_with_lights, Settings(use_importance=True, error_threshold=0.01))):
        out = {}
        for scale in (1.0, 1e-3, 1.001, 1e4):
            s = make(scale)
            pts = centroid_points(s)
            out[scale] = bake(s, pts, settings).combined
        assert out[1.0].min() > 0
        for scale in (1e-3, 1.001, 1e4):
            rel = np.abs(out[scale] / out[1.0] - 1)
            assert rel.max() < 1e-9, f"scale {scale}: max relative difference {rel.max():.3g}"


def test_thread_count_does_not_change_the_bake(monkeypatch):
    """One seed, one bake: with 1, 2 and 3 threads the lit room (importance, point and area
    lights) bakes the same elements, links and values bit for bit. Chunks draw from generators
    seeded before any runs and their results are taken in order (solver.parallel); the chunk
    sizes are made small here so that link pairs, light points and the gather's parts all come
    in several chunks even in this small room."""
    import solver.lights
    import solver.linking

    monkeypatch.setattr(solver.linking, "PAIR_CHUNK", 64)
    monkeypatch.setattr(solver.lights, "CHUNK_RAYS", 64)
    monkeypatch.setattr(solver.lights, "MIN_CHUNK", 8)
    s = lit_room_with_lights(1.0)
    pts = centroid_points(s)
    runs = [bake(s, pts, Settings(use_importance=True, error_threshold=0.01, threads=k)) for k in (1, 2, 3)]
    assert runs[0].combined.min() > 0
    for r in runs[1:]:
        assert r.report["totals"]["elements"] == runs[0].report["totals"]["elements"]
        assert r.report["totals"]["links"] == runs[0].report["totals"]["links"]
        np.testing.assert_array_equal(r.combined, runs[0].combined)


def test_frame_is_translation_safe_far_from_the_origin():
    """A room 1e6 m from the origin (a georeferenced model): embree traces in float32, so
    without centring a 1 m room there would be resolved to 6 cm. In its frame it bakes what
    the room at the origin bakes, to the gather's noise: measured mean 0.19 %, max 0.83 % (the
    input's own float64 rounding at 1e6 m, 1e-10 m, re-draws that noise where a choice ties)."""
    ref = lit_room().scene()
    far = lit_room().scene()
    far.vertices = far.vertices + np.array([1e6, -2e6, 3e5])
    a = bake(ref, centroid_points(ref), Settings(**QUICK)).combined
    b = bake(far, centroid_points(far), Settings(**QUICK)).combined
    rel = np.abs(b / a - 1)
    assert rel.mean() < 5e-3 and rel.max() < 2e-2, (rel.mean(), rel.max())


# -- dynamic range -------------------------------------------------------------------------------

def test_tiny_bright_emitter_over_large_dim_floor():
    """A 1 cm lamp of radiance 1e6 half a metre over a dim 20 m floor (rho 0.05, the lamp black):
    the floor's irradiance/pi is exactly 1e6 x the point-to-lamp form factor (the floor sees
    nothing else). Within 1 % at every point from under the lamp to 10 m away, where the
    value has fallen by 1e6: no loss of the small values, no banding, nothing negative."""
    b = Builder()
    b.grid((-0.005, -0.005, 0.5), (0, 0.01, 0), (0.01, 0, 0), n=1, rho=(0, 0, 0), emit=(1e6,) * 3)
    b.grid((-10, -10, 0), (20, 0, 0), (0, 20, 0), n=4, rho=(0.05,) * 3)
    s = b.scene()
    r_ = np.concatenate([[0], np.geomspace(0.01, 9.5, 15)])
    xy = np.column_stack([r_, 0.3 * r_])
    pts = floor_points(xy, tri=2)  # a floor triangle (one flat floor of one material: which does not matter)
    r = bake(s, pts, Settings(**QUICK))
    lamp = np.array([[-0.005, -0.005, 0.5], [0.005, -0.005, 0.5], [0.005, 0.005, 0.5], [-0.005, 0.005, 0.5]])
    f = point_polygon(pts.positions, np.tile(UP, (len(xy), 1)), np.broadcast_to(lamp, (len(xy), 4, 3)))
    lit = r.lighting[:, 0]
    assert np.all(np.isfinite(r.lighting)) and np.all(r.lighting >= 0) and np.all(r.combined >= 0)
    np.testing.assert_allclose(lit, 1e6 * f, rtol=0.01)


def test_emitters_spanning_eight_decades_in_one_scene():
    """Five closed boxes side by side, lamps of radiance 1e-4, 1e-2, 1, 1e2, 1e4, one each.

    - All lamps times 1e-6: every value times 1e-6 to 1e-9 relative (float64 rounding): no
      threshold or epsilon is absolute in radiance.
    - No refinement (budget 1, so every box has the same elements): each box's values divided
      by its lamp's strength agree with those of the unit-lamp box within 10 % (the boxes draw
      different random rays: 4.4-7.1 % worst point over three seeds, 1.0-1.1 % RMS; the final
      gather's pieces of these 0.5 m elements follow the lamp's first shot across them, which
      makes their shadow rays count for more). Float32 anywhere would quantise the 1e-4 box to
      steps of 1e4 x 6e-8 = 6e-4, several times its values.
    - Refined: effort follows power (the error is relative to the whole scene's response), so
      the dim boxes keep coarser elements; each stays within 10 % of the same box baked alone
      (measured 6.6-7.2 %, the brightest 1.2 %). No NaN, nothing < 0 anywhere."""
    strengths = np.array([1e-4, 1e-2, 1.0, 1e2, 1e4])

    def boxes(which, emit):
        b = Builder()
        for k in which:
            x = 2.0 * k
            b.box((x, 0, 0), (x + 1, 1, 1), n=2, rho=(0.6,) * 3)
            b.grid((x + 0.35, 0.35, 0.8), (0, 0.3, 0), (0.3, 0, 0), n=1, rho=(0, 0, 0), emit=(emit[k],) * 3)
        return b.scene()

    s = boxes(range(5), strengths)
    pts = centroid_points(s)
    per_box = len(s.triangles) // 5
    r = bake(s, pts, Settings(**QUICK)).combined
    dim = bake(boxes(range(5), strengths * 1e-6), pts, Settings(**QUICK)).combined
    np.testing.assert_allclose(dim, r * 1e-6, rtol=1e-9)

    fixed = bake(s, pts, Settings(**QUICK, max_elements=1)).combined
    assert np.all(np.isfinite(fixed)) and np.all(fixed >= 0)
    norm = fixed.reshape(5, per_box, 3) / strengths[:, None, None]
    spread = np.abs(norm / norm[2] - 1).max(axis=(1, 2))
    print("budget 1: per-box max relative difference to the unit box", np.round(spread, 4))
    assert spread.max() < 0.10

    assert np.all(np.isfinite(r)) and np.all(r >= 0)
    worst = []
    for k, e in enumerate(strengths):
        alone = boxes([k], strengths)
        own = bake(alone, centroid_points(alone), Settings(**QUICK)).combined
        worst.append(float(np.abs(r[k * per_box:(k + 1) * per_box] / own - 1).max()))
    print("refined: per-box max relative difference to the box alone", np.round(worst, 4))
    assert max(worst) < 0.10


# -- near-coincident geometry --------------------------------------------------------------------

def _room_values(gap, holed):
    """Lighting on floor and walls (centroids) of the lit room with the lamp ``gap`` below the ceiling.

    holed: the ceiling is a frame around the lamp's footprint instead of a whole quad (the
    reference: the lamp's upper side then lights nothing in the room)."""
    b = Builder()
    b.box((0, 0, 0), (1, 1, 1), n=2, rho=(0.6,) * 3)
    faces = np.concatenate(b.faces)
    if holed:  # drop the ceiling (the second face of the box: 4 quads) and frame the lamp instead
        keep = np.ones(len(faces), bool)
        keep[4:8] = False
        verts = np.concatenate(b.verts)
        b = Builder()
        b.verts, b.faces, b.count = [verts], [faces[keep]], len(verts)
        b.rho, b.emit = [(0.6,) * 3] * int(keep.sum()), [(0, 0, 0)] * int(keep.sum())
        for o, u, v in [((0, 0, 1), (0.35, 0, 0), (0, 1, 0)), ((0.65, 0, 1), (0.35, 0, 0), (0, 1, 0)),
                        ((0.35, 0, 1), (0.3, 0, 0), (0, 0.35, 0)), ((0.35, 0.65, 1), (0.3, 0, 0), (0, 0.35, 0))]:
            b.grid(o, v, u, n=1, rho=(0.6,) * 3)  # v x u: normal down, into the room
    b.grid((0.35, 0.35, 1 - gap), (0, 0.3, 0), (0.3, 0, 0), n=1, rho=(0, 0, 0), emit=(5.0,) * 3)
    s = b.scene()
    pts = centroid_points(s)
    below = pts.positions[:, 2] < 0.9  # floor and the lower part of the walls
    r = bake(s, pts, Settings(**QUICK))
    return r.lighting[below, 0], r


def test_emitter_a_tenth_of_a_millimetre_below_the_ceiling():
    """A lamp 0.1 mm under the ceiling lights the ceiling above it, but that light is trapped
    between the two (the lamp is black); the room below must see what it sees when the
    ceiling has a hole over the lamp. Floor and lower walls within 3 % per point (two bakes'
    spread across seeds is 1.3 %): a bright ceiling band straddling the lamp outline would leak
    (+9.5 % on average, +11.2 % at worst, before the ceiling was cut along the lamp's outline,
    solver/contact.py; 0.13 % at worst after)."""
    ref, _ = _room_values(1e-4, holed=True)
    got, r = _room_values(1e-4, holed=False)
    assert np.all(np.isfinite(got))
    rel = got / ref - 1
    print(f"gap 0.1 mm: floor/lower walls vs holed ceiling: max {np.abs(rel).max():.4f}, "
          f"mean {rel.mean():+.4f}")
    assert np.abs(rel).max() < 0.03


def test_coarse_room_level_does_not_depend_on_the_seed():
    """The lit room with two-triangle walls: a lamp 20 cm under the ceiling shades part of each
    big ceiling triangle from the floor's. 4 shadow rays a link found or missed that by seed, and
    the floor's mean moved with it (8 seeds: 2.8 % from the lowest to the highest); pairs with a
    large form factor now get 16 (0.56 %). Bar 1.5 %."""
    s, ft = room_floor_scene(FLOOR)
    means = np.array([probe(s, GRID_XY, ft, seed=seed)[0].mean() for seed in range(8)])
    spread = (means.max() - means.min()) / means.mean()
    print(f"floor means over 8 seeds: {np.round(means, 4)}, spread {spread:.4f}")
    assert spread < 0.015


def test_coplanar_overlapping_faces():
    """A second quad lying in the floor plane over half of the floor (same material): the floor's
    values, and the overlapping quad's at the same points, equal the plain floor's within 3 %
    (twice the 1.3 % per-point spread of bakes with different seeds). No z-fighting spikes, nothing non-finite.
    Measured: floor 1.6 %, overlap 0.8 % at worst, since the floor is cut along the quad's outline
    and the floor's pieces under it are lit once, as the quad (solver/contact.py); before, both
    were in the transport and the whole floor baked 2.1-4.8 % darker."""
    s, ft = room_floor_scene(FLOOR + [[(0.2, 0.2, 0), (0.8, 0.2, 0), (0.8, 0.8, 0), (0.2, 0.8, 0)]])
    plain_s, plain_ft = room_floor_scene(FLOOR)
    ref = probe(plain_s, GRID_XY, plain_ft)[0]
    under = probe(s, GRID_XY, ft[:2])[0]  # the floor's own triangles
    inner = (GRID_XY > 0.2).all(1) & (GRID_XY < 0.8).all(1)
    over = probe(s, GRID_XY[inner], ft[2:])[0]  # the overlapping quad's triangles
    for name, got, want in (("floor", under, ref), ("overlap", over, ref[inner])):
        rel = got / want - 1
        print(f"{name}: max {np.abs(rel).max():.4f}, mean {rel.mean():+.4f}")
        assert np.all(np.isfinite(got)) and np.abs(rel).max() < 0.03, (name, rel)


def test_closed_room_lit_from_outside_stays_dark():
    """A closed box whose walls meet edge to edge without sharing vertices (and whose walls
    are split 3 x 3 against a 2 x 2 floor, so no edge is shared either), under a bright sky
    and a sun: inside, every value is below 1e-6 of the outside's (a single leaking ray per
    point would give ~1e-3)."""
    from solver import SunLight

    b2 = Builder()  # floor and ceiling 2 x 2, normals inward
    for o, u, v in [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((0, 0, 1), (0, 1, 0), (1, 0, 0))]:
        b2.grid(o, u, v, n=2, rho=(0.8,) * 3)
    walls = Builder()
    for o, u, v in [((0, 0, 0), (0, 0, 1), (1, 0, 0)), ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
                    ((0, 0, 0), (0, 1, 0), (0, 0, 1)), ((1, 0, 0), (0, 0, 1), (0, 1, 0))]:
        walls.grid(o, u, v, n=3, rho=(0.8,) * 3)
    p = Polys().builder(b2).builder(walls)
    sun = SunLight(direction=np.array([0.3, 0.2, -1.0]) / np.linalg.norm([0.3, 0.2, -1.0]),
                   strength=np.full(3, 5.0))
    s = p.scene(environment=np.full(3, 2.0), lights=[sun])
    pts = centroid_points(s)
    inside = BakePoints(pts.positions, pts.normals, pts.triangles)
    outside = BakePoints(pts.positions, -pts.normals, pts.triangles)
    centre = np.array([0.5, 0.5, 0.5])
    inward = np.einsum("nc,nc->n", pts.normals, centre - pts.positions) > 0
    inside.normals = np.where(inward[:, None], pts.normals, -pts.normals)
    outside.normals = -inside.normals
    r_in = bake(s, inside, Settings(**QUICK))
    r_out = bake(s, outside, Settings(**QUICK))
    print(f"inside max {r_in.combined.max():.3g}, outside min {r_out.combined.min():.3g}")
    assert r_out.combined.min() > 0.1
    assert r_in.combined.max() < 1e-6 * r_out.combined.max()


def test_dark_room_beside_a_lit_one_stays_dark():
    """Two closed boxes 1 m apart, a bright lamp in one: every value in the other is exactly 0
    (no link, cluster or gather may carry light through closed walls)."""
    b = lit_room(n=2, lamp=1e4)
    b.box((2, 0, 0), (3, 1, 1), n=2, rho=(0.6,) * 3)
    s = b.scene()
    pts = centroid_points(s)
    dark = pts.positions[:, 0] > 1.5
    r = bake(s, pts, Settings(**QUICK))
    print(f"dark room max {r.combined[dark].max():.3g}, lit room min {r.combined[~dark].min():.3g}")
    assert r.combined[~dark].min() > 0
    assert r.combined[dark].max() == 0


# -- degenerate geometry -------------------------------------------------------------------------

def _compare_floor(floor_polys, xy, ref, tol, what):
    s, ft = room_floor_scene(floor_polys)
    return _compare_floor_scene(s, ft, xy, ref, tol, what)


def _compare_floor_scene(s, ft, xy, ref, tol, what):
    got, r = probe(s, xy, ft)
    assert np.all(np.isfinite(r.combined)) and np.all(r.combined >= 0)
    rel = got / ref - 1
    k = np.argmax(np.abs(rel))
    print(f"{what}: max relative difference {rel[k]:+.4f} at {xy[k]}, mean {rel.mean():+.4f}")
    assert np.abs(rel).max() < tol, f"{what}: {rel[k]:+.4f} at {xy[k]}"
    return r


def test_sliver_faces_aspect_1e4(plain_floor):
    """The floor split 1 m x 0.1 mm slivers (aspect 1e4) down its middle: points on and beside
    them equal the plain floor's within 3 % (twice the 1.3 % per-point spread of bakes with different seeds)."""
    w = 1e-4
    polys = [[(0, 0, 0), (1, 0, 0), (1, 0.5 - w, 0), (0, 0.5 - w, 0)],
             [(0, 0.5 - w, 0), (1, 0.5 - w, 0), (1, 0.5, 0), (0, 0.5, 0)],
             [(0, 0.5, 0), (1, 0.5, 0), (1, 0.5 + w, 0), (0, 0.5 + w, 0)],
             [(0, 0.5 + w, 0), (1, 0.5 + w, 0), (1, 1, 0), (0, 1, 0)]]
    xy = LINE_XY + [0, -w / 2]
    _compare_floor(polys, xy, plain_floor["line"], 0.03, "slivers")


def _room_with_top_strip(strip):
    """The lit room (n = 2), its y = 0 wall's top `strip` metres a face row of its own (0: none)."""
    b = Builder()
    X, Y, Z = np.eye(3)
    lo = np.zeros(3)
    for o, u, v in [(lo, Y, X), (lo + Z, X, Y), (lo + Y, Z, X), (lo, Z, Y), (lo + X, Y, Z)]:
        b.grid(o, v, u, 2, (0.6,) * 3)
    b.grid(lo, Z * (1 - strip), X, 2, (0.6,) * 3)
    if strip:
        b.grid(lo + Z * (1 - strip), Z * strip, X, 2, (0.6,) * 3)
    b.grid((0.35, 0.35, 0.8), (0, 0.3, 0), (0.3, 0, 0), n=1, rho=(0, 0, 0), emit=(5.0,) * 3)
    return b.scene()


def test_corners_of_a_tenth_of_a_millimetre_strip_along_the_ceiling():
    """A wall whose top 0.1 mm is a row of faces of its own (a bevel, a trim): the corners on the
    ceiling line are baked as the plain wall's are, within 5 % (bakes of the two meshes differ by
    ~1-2 % per point). They sat on the ceiling's plane before: pushed 1e-5 of the diagonal toward
    the centroid of a 0.1 mm x 0.5 m triangle, they moved along the edge, not off it, saw nothing
    and baked 0."""
    results = {}
    for strip in (0.0, 1e-4):
        s = _room_with_top_strip(strip)
        t = s.vertices[s.triangles]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        top = (t[:, :, 2] > 1 - 1e-9) & (np.abs(t[:, :, 1]) < 1e-9) & (n[:, None, 1] > 0.5)
        tri, corner = np.nonzero(top)
        pts = BakePoints(t[tri, corner], n[tri], tri)
        r = bake(s, pts, Settings(**QUICK))
        key = np.round(pts.positions[:, 0] * 1e6).astype(np.int64)
        results[strip] = {k: r.combined[key == k, 0].mean() for k in np.unique(key)}
    plain, strip = results[0.0], results[1e-4]
    rel = np.array([strip[k] / plain[k] - 1 for k in plain])
    print(f"strip corners vs plain wall corners: {np.round(rel, 4)}")
    assert min(strip.values()) > 0
    assert np.abs(rel).max() < 0.05


def test_faces_of_area_1e12(plain_floor):
    """Micro-faces of 1e-6 m x 1e-6 m (1e-12 m^2) lying on the floor at the probe points:
    the floor around them bakes as the plain floor within 3 %, and they themselves get a
    finite, non-negative value within 5 % of the floor's (they see what the floor sees)."""
    d = 1e-6
    micro = [[(x, y, 0), (x + d, y, 0), (x + d, y + d, 0), (x, y + d, 0)] for x, y in GRID_XY[::6]]
    _compare_floor(FLOOR + micro, GRID_XY, plain_floor["grid"], 0.03, "floor beside 1e-12 m^2 faces")
    s, ft = room_floor_scene(FLOOR + micro)
    got, _ = probe(s, GRID_XY[::6] + d / 2, ft[2:])
    rel = np.abs(got / plain_floor["grid"][::6] - 1)
    print(f"1e-12 m^2 faces: max {rel.max():.4f}")
    assert rel.max() < 0.05


def test_duplicate_faces(plain_floor):
    """The floor quad twice with identical corners, and a third time with its winding reversed: one
    surface, lit once (a warning says so; lit twice, the room saw the floor twice and the floor came
    out 7 % darker). Points on every copy bake like the plain floor within 3 % (twice the 1.3 %
    per-point spread of bakes with different seeds)."""
    c = FLOOR[0]
    flipped = [[c[0], c[3], c[2], c[1]]]  # reversed winding, same diagonal: the same two triangles
    s, ft = room_floor_scene(FLOOR + FLOOR + flipped)
    events = []
    bake(s, floor_points(GRID_XY[:1], tri=int(ft[0])), Settings(**QUICK), on_event=events.append)
    assert any(e.kind == "WARN" and "4 duplicate triangles" in e.message for e in events)
    for copy in (ft[:2], ft[2:4]):
        _compare_floor_scene(s, copy, GRID_XY, plain_floor["grid"], 0.03, f"duplicate floor {copy}")
    flip = probe(s, GRID_XY, ft[4:])[1]  # the reversed copy's front faces down: it bakes the floor's
    assert np.all(np.isfinite(flip.combined))  # underside, which sees nothing but the copies' backs


def test_lamp_coinciding_with_a_wall_face_is_kept():
    """A lamp given as a copy of one ceiling quad (the same corners): of the two, the one that emits
    stands for the surface, so the room bakes as when that quad itself is the lamp, within 3 %
    (twice the per-point spread of bakes with different seeds)."""
    def room(copy):
        b = Builder().box((0, 0, 0), (1, 1, 1), n=2, rho=(0.6,) * 3)
        if copy:  # the ceiling (second face of the box, quads 4-7): its first quad again, emitting
            verts = np.concatenate(b.verts)
            b.verts.append(verts[b.faces[1][0]])
            b.faces.append(np.arange(4)[None] + b.count)
            b.count += 4
            b.rho.append((0.0,) * 3)
            b.emit.append((5.0,) * 3)
        else:
            b.rho[4], b.emit[4] = (0.0,) * 3, (5.0,) * 3
        return b.scene()

    s, ref = room(True), room(False)
    events = []
    pts = centroid_points(ref)  # the same points: the copy's triangles come last
    got = bake(s, pts, Settings(**QUICK), on_event=events.append).combined
    assert any(e.kind == "WARN" and "2 duplicate triangles" in e.message for e in events)
    want = bake(ref, pts, Settings(**QUICK)).combined
    rel = np.abs(got / want - 1).max()
    print(f"lamp as a copy of a ceiling quad: max {rel:.4f}")
    assert rel < 0.03


def test_zero_area_faces(plain_floor):
    """Collinear and single-point triangles in the floor are dropped with a warning; the floor
    bakes as the plain one (3 %), and points on the degenerate faces (with the normal the
    exporter gives them) come out finite and non-negative."""
    s, ft = room_floor_scene(FLOOR + [[(0.2, 0.2, 0), (0.4, 0.4, 0), (0.6, 0.6, 0)],
                                      [(0.5, 0.5, 0), (0.5, 0.5, 0), (0.5, 0.5, 0)]])
    events = []
    # the probe's points, each on the floor triangle under it (all on the first, the points over
    # the second moved the estimate at the points, and the bake stopped a round early)
    got, r = probe(s, GRID_XY, ft[:2], on_event=events.append)
    assert any(e.kind == "WARN" and "2 zero-area" in e.message for e in events)
    rel = np.abs(got / plain_floor["grid"] - 1)
    print(f"floor beside zero-area faces: max {rel.max():.4f}")
    assert rel.max() < 0.03
    zero = ft[-2:]
    zp = BakePoints(s.vertices[s.triangles[zero]].reshape(-1, 3), np.tile(UP, (6, 1)), np.repeat(zero, 3))
    z = bake(s, zp, Settings(**QUICK))
    assert np.all(np.isfinite(z.combined)) and np.all(z.combined >= 0)
    assert z.lighting[:, 0].min() > 0.5 * plain_floor["grid"].min()  # they see the room like the floor


def test_non_planar_ngon(plain_floor):
    """The floor as an octagon-with-centre fan whose rim bobs +-2 mm (a non-planar n-gon,
    fan-triangulated as the exporter does): values near the plain floor's within 4 %
    (2 mm of height in a 1 m room moves the irradiance by ~0.5 %; the rest is two bakes' spread)."""
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    rim = np.column_stack([0.5 + 0.7 * np.cos(ang), 0.5 + 0.7 * np.sin(ang), 0.002 * (-1) ** np.arange(16)])
    rim[:, :2] = np.clip(rim[:, :2], 0, 1)
    xy = GRID_XY[(np.abs(GRID_XY - 0.5) < 0.3).all(1)]
    ref = plain_floor["grid"][(np.abs(GRID_XY - 0.5) < 0.3).all(1)]
    _compare_floor([list(rim)], xy, ref, 0.04, "non-planar 16-gon")


def test_t_junctions(plain_floor):
    """The floor as one half quad beside four quarter quads: their corners sit on the middle
    of the half quad's edge (T-junctions). Points along a line across that edge equal the
    plain floor's within 3 % (no dark or bright seam)."""
    polys = [[(0, 0, 0), (0.5, 0, 0), (0.5, 1, 0), (0, 1, 0)]]
    for y0 in (0, 0.25, 0.5, 0.75):
        polys.append([(0.5, y0, 0), (1, y0, 0), (1, y0 + 0.25, 0), (0.5, y0 + 0.25, 0)])
    xy = np.column_stack([np.linspace(0.05, 0.95, 19), np.full(19, 0.5)])
    _compare_floor(polys, xy, plain_floor["line"], 0.03, "T-junctions")


# -- size ----------------------------------------------------------------------------------------

def test_element_budget_stops_refinement_and_says_so():
    """A room that wants thousands of elements at error 0.001 bakes within a budget of 600;
    the report's stop reason and a warning say the budget was reached."""
    s = lit_room(n=2).scene()
    events = []
    r = bake(s, centroid_points(s), Settings(use_importance=False, error_threshold=0.001, max_elements=600),
             on_event=events.append)
    assert r.report["totals"]["elements"] <= 600
    assert r.report["stop_reason"] == "element budget reached"
    assert any(e.kind == "WARN" and "element budget" in e.message for e in events)
    assert np.all(np.isfinite(r.combined)) and r.combined[:, 0].min() > 0


def test_the_element_budget_is_used_and_named_only_when_reached():
    """Refinement counts the elements a round's splits really make (a split opens one end of
    each chosen link, and an element split before makes none): a bake stopped by the budget has
    used it, and one whose threshold is met first says that. The count before, both ends of
    every chosen link, stopped this room at 1230 of 3000 elements and still named the budget.
    Bars: at least 95 % of the budget used (a round's last splits may not fit in it). Error
    0.002 wants more than 3000 (0.004 meets its threshold at 1314 elements since the estimate
    measures the change at the bake points, 2026-12-24)."""
    s = lit_room(n=4).scene()
    pts = centroid_points(s)
    full = bake(s, pts, Settings(use_importance=False, error_threshold=0.002, max_elements=3000))
    assert full.report["stop_reason"] == "element budget reached"
    assert 0.95 * 3000 <= full.report["totals"]["elements"] <= 3000
    loose = bake(s, pts, Settings(use_importance=False, error_threshold=0.04, max_elements=3000))
    assert loose.report["stop_reason"] == "error threshold reached"
    assert loose.report["totals"]["elements"] < 3000


def test_a_loose_threshold_stops_after_a_small_round():
    """A round that grew the work (leaves + links) by less than MIN_GROWTH counts with its
    change scaled up to one that grew by MIN_GROWTH: this room's first round grows it 1.19x and
    changes the light at the bake points by 0.27 %, so at a threshold of 0.01 (scaled:
    2 x 0.29 %) the bake stops there, and at 0.004 it refines on (before, a round below
    MIN_GROWTH never counted, so every threshold took a second round here)."""
    import sys

    growth = sys.modules["solver.bake"].MIN_GROWTH
    s = lit_room(n=4).scene()
    pts = centroid_points(s)
    loose = bake(s, pts, Settings(use_importance=False, error_threshold=0.01))
    it = loose.report["iterations"]
    assert len(it) == 2 and loose.report["stop_reason"] == "error threshold reached"
    grew = (it[1]["leaves"] + it[1]["links"]) / (it[0]["leaves"] + it[0]["links"])
    assert 1.0 < grew < growth
    tight = bake(s, pts, Settings(use_importance=False, error_threshold=0.004))
    assert len(tight.report["iterations"]) > 2


def test_the_round_limit_is_its_own_stop_reason(monkeypatch):
    """Refinement that runs out of rounds before its estimate meets the threshold must not
    report "error threshold reached" (it did). The limit is lowered to 2 rounds so that a
    threshold of 1e-9 cannot be met in them."""
    import sys

    monkeypatch.setattr(sys.modules["solver.bake"], "MAX_ROUNDS", 2)
    s = lit_room(n=1).scene()
    r = bake(s, centroid_points(s), Settings(use_importance=False, error_threshold=2e-10))
    assert len(r.report["iterations"]) == 3
    assert r.report["stop_reason"] == "round limit reached"
    assert r.report["iterations"][-1]["estimated_error"] > 1e-9


def test_refinement_stops_when_its_estimate_stops_falling():
    """A stiff white room (rho 0.97, a 20 cm lamp 1 cm under the ceiling) asked for 1e-6: its
    estimate rises after the first round (3.2e-3, 1.3e-2, 2.8e-2 from 542 to 2950 elements,
    2026-12-22), as the change of a round is then sampling noise, and further rounds of ~2.3x
    the work each would run on to the budget (a furnished room at 0.004 took 764k elements and
    240 s without this stop). The bake stops at the first round (from the fourth) whose estimate is
    not below STALL_SHARE of the larger of the two before, says why, and warns that the threshold
    was not reached."""
    import sys

    share = sys.modules["solver.bake"].STALL_SHARE
    b = Builder().box((0, 0, 0), (3, 3, 2.5), n=4, rho=(0.97, 0.97, 0.97))
    b.grid((1.4, 1.4, 2.49), (0, 0.2, 0), (0.2, 0, 0), n=1, rho=(0, 0, 0), emit=(100.0, 100.0, 100.0))
    s = b.scene(detectors=[camera((0.3, 0.3, 1.6), (2.5, 2.6, 0.9), res=(64, 64), lens=16)])
    events = []
    r = bake(s, centroid_points(s), Settings(error_threshold=1e-6, max_elements=30000), on_event=events.append)
    est = [i["estimated_error"] for i in r.report["iterations"]]
    assert r.report["stop_reason"] == "estimate stopped falling"
    assert len(est) >= 4 and est[-1] > share * max(est[-3], est[-2])
    assert all(est[k] <= share * max(est[k - 2], est[k - 1]) for k in range(3, len(est) - 1))
    assert r.report["totals"]["elements"] < 30000
    assert any(e.kind == "WARN" and "not reached" in e.message for e in events)


def test_budget_below_the_input_faces_still_bakes():
    """A budget smaller than the input face count: no refinement at all, a valid bake, the report says so."""
    s = lit_room(n=4).scene()
    r = bake(s, centroid_points(s), Settings(use_importance=False, max_elements=10))
    assert r.report["stop_reason"] == "element budget reached"
    assert np.all(np.isfinite(r.combined)) and r.combined[:, 0].min() > 0


def test_budgets_come_from_the_memory_and_cap_what_is_asked():
    """Budgets are shares of the memory available (0 = the memory decides, a larger number is
    trimmed to it and says so, a smaller one stands); exact integer arithmetic, no tolerance."""
    gib = 1 << 30
    assert budget.element_budget(0, memory=10 * gib) == (int(0.1 * 10 * gib / 1000), False)
    assert budget.link_budget(0, memory=10 * gib) == (int(0.5 * 10 * gib / 400), False)
    assert budget.element_budget(5000, memory=10 * gib) == (5000, False)
    assert budget.element_budget(10 ** 9, memory=10 * gib) == (int(0.1 * 10 * gib / 1000), True)
    assert budget.link_budget(10 ** 12, memory=10 * gib) == (int(0.5 * 10 * gib / 400), True)
    assert budget.element_budget(0, memory=0) == (budget.MIN_ELEMENT_BUDGET, False)
    assert budget.link_budget(0, memory=0) == (budget.MIN_LINK_BUDGET, False)


def test_element_budget_larger_than_the_memory_is_held_to_it(monkeypatch):
    """With 20 MB available (so 2000 elements at a tenth of it, floor lowered for the test), asking
    for a million elements bakes within 2000, warns and reports the budget it used."""
    monkeypatch.setattr(budget, "available_memory", lambda: 20_000_000)
    monkeypatch.setattr(budget, "MIN_ELEMENT_BUDGET", 0)
    s = lit_room(n=4).scene()
    events = []
    r = bake(s, centroid_points(s), Settings(use_importance=False, error_threshold=0.0002, max_elements=10 ** 6),
             on_event=events.append)
    assert r.report["link_budget"]["max_elements"] == 2000
    assert r.report["stop_reason"] == "element budget reached" and r.report["totals"]["elements"] <= 2000
    assert any(e.kind == "WARN" and "element budget of 1000000 is more than" in e.message for e in events)
    assert np.all(np.isfinite(r.combined)) and r.combined[:, 0].min() > 0


def test_link_budget_caps_first_links_and_refinement_and_says_so():
    """A 770-triangle room whose first links number 30.6k, baked with a budget of 5000 links:
    linking stops splitting at the budget (coarse cluster links carry the rest), refinement
    stays within it, a warning and the report say so, and the bake is still close to the
    unbudgeted one (measured 2.3 % relative RMS; bar 5 %: the final gather takes the first
    bounce itself, so coarse links cost only indirect accuracy)."""
    s = lit_room(n=8).scene()
    pts = centroid_points(s)
    free = bake(s, pts, Settings(**QUICK))
    assert not free.report["link_budget"]["first_links_capped"]
    assert free.report["link_budget"]["first_links"] > 20_000
    events = []
    r = bake(s, pts, Settings(**QUICK, max_links=5000), on_event=events.append)
    assert r.report["link_budget"]["first_links_capped"] and r.report["link_budget"]["first_links"] <= 5000
    assert r.report["totals"]["links"] <= 5000
    assert r.report["stop_reason"] == "link budget reached"
    assert any(e.kind == "WARN" and "link budget" in e.message for e in events)
    assert np.all(np.isfinite(r.combined)) and r.combined.min() > 0
    rms = np.sqrt(((r.combined / free.combined - 1) ** 2).mean())
    assert rms < 0.05, rms


# -- bad input -----------------------------------------------------------------------------------

def test_nan_and_inf_vertices_are_excluded_with_a_warning():
    """Faces touching a NaN or inf vertex are dropped (warning), the rest bakes as without them
    within 3 %, and points on the broken faces come out finite (0), never NaN."""
    s = lit_room().scene()
    n = len(s.triangles)
    bad = Scene(np.concatenate([s.vertices, [[np.nan, 0, 0], [np.inf, 1, 0], [0, -np.inf, 1]]]),
                np.concatenate([s.triangles, [[len(s.vertices), 0, 1], [len(s.vertices) + 1, 2, 3],
                                              [len(s.vertices) + 2, 4, 5]]]),
                np.concatenate([s.reflectance, np.full((3, 3), 0.5)]),
                np.concatenate([s.emission, np.zeros((3, 3))]))
    pts = centroid_points(s)
    extra = BakePoints(np.concatenate([pts.positions, [[np.nan, 0, 0], [np.inf, 0, 0], [0, 0, 0]]]),
                       np.concatenate([pts.normals, [[0, 0, 1], [0, 0, 1], [np.nan, 0, 0]]]),
                       np.concatenate([pts.triangles, [n, n + 1, n + 2]]))
    events = []
    r = bake(bad, extra, Settings(**QUICK), on_event=events.append)
    assert any(e.kind == "WARN" and "NaN/inf" in e.message for e in events)
    assert np.all(np.isfinite(r.combined)) and np.all(np.isfinite(r.lighting))
    ref = bake(s, pts, Settings(**QUICK)).combined
    np.testing.assert_allclose(r.combined[:n], ref, rtol=0.03)


def test_broken_points_gathered_after_the_bake_are_zero_not_nan():
    """BakeResult.evaluate (texels, refined-mesh vertices) treats NaN/inf points as bake() does."""
    s = lit_room().scene()
    r = bake(s, centroid_points(s), Settings(**QUICK))
    pts = BakePoints(np.array([[0.5, 0.5, 0.0], [np.nan, 0.5, 0.0], [0.5, 0.5, 0.0]]),
                     np.array([[0, 0, 1.0], [0, 0, 1.0], [np.inf, 0, 1.0]]), np.array([0, 0, 0]))
    events = []
    comb, lit = r.evaluate(pts, on_event=events.append)
    assert np.all(np.isfinite(comb)) and np.all(np.isfinite(lit))
    assert lit[0, 0] > 0 and np.all(lit[1:] == 0)
    assert any(e.kind == "WARN" and "NaN/inf" in e.message for e in events)


def test_nan_inf_negative_emission_and_reflectance_are_defaulted_with_a_warning():
    s = lit_room().scene()
    s.reflectance[0] = [np.nan, 0.5, 0.5]
    s.reflectance[1] = [-0.5, 0.5, 0.5]
    s.emission[2] = [-3.0, 0, 0]
    s.emission[3] = [np.inf, 0, 0]
    s.emission[4] = [np.nan, 0, 0]
    events = []
    r = bake(s, centroid_points(s), Settings(**QUICK), on_event=events.append)
    warns = " | ".join(e.message for e in events if e.kind == "WARN")
    assert "negative" in warns and "non-finite" in warns, warns
    assert np.all(np.isfinite(r.combined)) and np.all(r.combined >= 0)


def test_no_camera_with_importance_warns_and_bakes_view_independently():
    s = lit_room().scene()
    events = []
    r = bake(s, centroid_points(s), Settings(error_threshold=0.01), on_event=events.append)
    assert any(e.kind == "WARN" and "no camera" in e.message for e in events)
    assert r.report["importance"] is False


@pytest.mark.parametrize("bad", [dict(error_threshold=0.0), dict(error_threshold=float("nan")),
                                 dict(max_elements=-5), dict(max_links=-1), dict(max_links=2.5),
                                 dict(time_limit=float("inf")), dict(threads=0),
                                 dict(error_threshold="0.1"), dict(seed=-1)])
def test_invalid_settings_are_a_clear_error_before_any_work(bad):
    s = lit_room().scene()
    events = []
    with pytest.raises(SceneError) as e:
        bake(s, centroid_points(s), Settings(**bad), on_event=events.append)
    assert next(iter(bad)) in str(e.value) and "\n" not in str(e.value)
    assert events == []  # nothing started


@pytest.mark.parametrize("bad", [dict(resolution=(0, 64)), dict(resolution=(64, -1)), dict(projection="FISHEYE"),
                                 dict(lens=0.0), dict(ortho_scale=-1.0, projection="ORTHO")])
def test_invalid_camera_is_a_clear_error_before_any_work(bad):
    s = lit_room().scene()
    cam = camera((0.5, 0.1, 0.5), (0.5, 0.9, 0.5))
    for k, v in bad.items():
        setattr(cam, k, v)
    s.detectors = [cam]
    events = []
    with pytest.raises(SceneError, match="camera"):
        bake(s, centroid_points(s), Settings(error_threshold=0.01), on_event=events.append)
    assert events == []


def test_mismatched_array_shapes_are_a_clear_error():
    s = lit_room().scene()
    s.reflectance = s.reflectance[:-1]
    with pytest.raises(SceneError, match="reflectance"):
        bake(s, centroid_points(s), Settings(**QUICK))
    s = lit_room().scene()
    pts = centroid_points(s)
    pts.triangles = pts.triangles[:-1]
    with pytest.raises(SceneError, match="bake points"):
        bake(s, pts, Settings(**QUICK))


@pytest.mark.parametrize("rho_lamp", [1e-3, 1e-5, 1e-6, 1e-8])
def test_adjoint_identity_with_a_nearly_black_surface(rho_lamp):
    """A lamp of reflectance rho_lamp in the lit room, seen by a camera: <E, Psi> = <R, B> to 1e-6
    (test_solve's bar). Below 1e-9 a reflectance is treated as black (1/rho would overflow). The CG
    converges in the preconditioned norm, so the huge diagonal A/rho of such a patch does not
    swamp the others' residuals (with the plain norm: 1e-6 off at rho 1e-6, 6e-5 at 1e-8)."""
    b = lit_room(n=2)
    b.rho[-1] = (rho_lamp,) * 3
    s = b.scene(detectors=[camera((0.5, 0.1, 0.5), (0.5, 0.9, 0.4), res=(16, 16))])
    r = bake(s, centroid_points(s), Settings(error_threshold=0.02))
    assert r.report["importance"]
    assert r.report["detector_response"]["relative_difference"] < 1e-6


def test_refinement_stops_when_its_estimate_falls_too_slowly(monkeypatch):
    """From the fourth round, when the last three rounds' rate (estimate ~ work^-slope) says the
    threshold needs more than SLOW_WORK times the work of the round just done, the bake stops,
    says why and warns with the rate. With SLOW_WORK 1 any falling estimate short of the
    threshold stops at the fourth round."""
    import sys

    from solver.estimate import work_to_threshold

    monkeypatch.setattr(sys.modules["solver.bake"], "SLOW_WORK", 1.0)
    s = lit_room(n=2).scene()
    events = []
    r = bake(s, centroid_points(s), Settings(use_importance=False, error_threshold=1e-9), on_event=events.append)
    its = r.report["iterations"]
    assert r.report["stop_reason"] == "estimate falls too slowly"
    assert len(its) == 4
    est = [i["estimated_error"] for i in its[1:]]
    work = [i["leaves"] + i["links"] for i in its[1:]]
    assert work_to_threshold(est, work, 1e-9) > 1.0
    assert any(e.kind == "WARN" and "not reached" in e.message and "the work" in e.message for e in events)
