"""Bake points where faces meet at a concave edge: a room's corners, a block's foot.

A point a few micrometres off the edge where a wall meets the ceiling sees the wall fill half
its hemisphere, and nearly all of that light leaves the wall within micrometres of the edge:
it is the wall's radiosity *at the edge*. The gather reads the wall's element there, constant
over centimetres and brighter than the edge (the lamp's light grazes the top of the wall), so
such points baked up to 70 % bright on the Cornell box (86 % of its in-view squared error).
The wall's value at the edge is a point value too, and it sees the ceiling the same way; so the
points on either side of an edge form a small linear system

    B_x = pi emit_x + rho_x (O_x + sum_t w_t B_y(t)),

O_x being what x gathers from everything but the sources that touch it and w_t the visible
form factor of each touching source t, y(t) the point on that source's face at the edge.
Each gathered point gets a partner point on every element it touches, gathered like it; a
partner's touches go back to its point or to the point's other partners (a room corner's three
faces), or else keep the element's value. Jacobi iterations solve the system: each hop passes on
at most rho times the touching share of the hemisphere (1/2 at a right angle).

A point near an edge but not on it (a lightmap texel a few millimetres from the wall) sees
mostly the wall's strip along the edge, whose radiosity lies between the edge's and the
element's: sources that meet the point's plane within NEAR_EDGE of their element's size are
coupled too, to one partner per plane at the point's foot on the edge, keeping a share of the
element value that grows linearly with their distance (0 at the edge, all of it at the reach).
On the Cornell lightmaps the ceiling's border texels were 6-9 % bright without it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cluster import ranges
from .hierarchy import barycentric

TOUCH = 1e-4  # of the scene diagonal: a source this close to a point touches it
# A source that meets the point's own plane (a wall below a ceiling point near their edge) and
# passes within NEAR_EDGE of its element's size of the point touches it too, with a share of its
# element value that grows with that distance: such a point sees mostly the source's strip along
# the edge, whose radiosity is between the edge's (solved here) and the element's
NEAR_EDGE = 0.5
PLANE_COS = 0.999  # a partner lies on a touching source's plane when their normals agree this well ...
PLANE_GAP = 10.0  # ... and it is within this many TOUCH distances of the plane
SWEEPS = 60  # Jacobi sweeps (rho = 0.999 on both faces of a right angle still gains 1e-5 per 20)


@dataclass
class Touch:
    point: np.ndarray  # (R,) index of the gathered point
    element: np.ndarray  # (R,) the source leaf element ...
    side: np.ndarray  # (R,) ... and its side facing the point
    weight: np.ndarray  # (R,) visible form factor the gather gave the source
    where: np.ndarray  # (R, 3) the source's point nearest the gathered point
    inside: np.ndarray  # (R, 3) the centre of the source sub-triangle
    radiosity: np.ndarray  # (R, C) the radiosity the gather gave the source
    share: np.ndarray  # (R,) of it kept in the coupled value (0 at the edge, 1 at NEAR_EDGE)

    @staticmethod
    def join(parts: list, channels: int = 1) -> "Touch":
        if not parts:
            return Touch(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                         np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, channels)), np.zeros(0))
        return Touch(*(np.concatenate([getattr(t, k) for t in parts]) for k in
                       ("point", "element", "side", "weight", "where", "inside", "radiosity", "share")))


    def of_points(self, points: np.ndarray, as_points: np.ndarray) -> "Touch":
        """The records of points (K,) (repeats allowed), relabelled as_points (K,)."""
        order = np.argsort(self.point, kind="stable")
        start = np.searchsorted(self.point[order], points)
        stop = np.searchsorted(self.point[order], points, side="right")
        rec = order[ranges(start, stop)]
        out = Touch(*(getattr(self, k)[rec] for k in ("point", "element", "side", "weight", "where", "inside",
                                                      "radiosity", "share")))
        out.point = np.repeat(as_points, stop - start)
        return out


def closest_on_triangles(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,3) points of triangles tri (N,3,3) nearest p (N,3): the projection, with its barycentrics
    clamped into the triangle (exact inside and beside an edge, which is all a touch needs)."""
    w = np.clip(barycentric(tri, p), 0.0, None)
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    return np.einsum("nk,nkc->nc", w, tri)


def touching(point, p, n, tri, element, side, weight, radiosity, reach, tol) -> Touch:
    """The gathered (point, source sub-triangle) pairs whose source passes within tol of the point
    (p, normal n), or meets its plane and passes within reach (NEAR_EDGE x its element's size,
    at least tol) of it."""
    where = closest_on_triangles(tri, p)
    d = np.sqrt(np.einsum("nc,nc->n", where - p, where - p))
    meets = np.abs(np.einsum("nkc,nc->nk", tri - p[:, None, :], n)).min(axis=1) < tol
    near = (d < tol) | (meets & (d < reach))
    share = np.where(d < tol, 0.0, np.clip(d / reach, 0.0, 1.0))
    return Touch(point[near], element[near], side[near], weight[near], where[near], tri[near].mean(axis=1),
                 radiosity[near], share[near])


def couple(irr, rho, emit, points, normals, touches: Touch, h, gather_partners, tol):
    """(P, C) irradiance at the points with what the gather read for the touching sources replaced by
    the solved values at the edge. irr (P, C) as gathered; rho, emit (P, C) of the points' faces;
    touches their Touch records; gather_partners(where (Q,3), inside (Q,3), element (Q,), side (Q,))
    -> (irr, rho, emit, positions, normals, touches) of partner points placed at `where` on those
    sources, moved toward `inside`."""
    if len(touches.point) == 0:
        return irr
    n_pts = len(irr)
    # each touched element gets a partner, at the nearest point of its strongest touching piece and
    # just inside that piece: beside a block's corner the floor is lit on one side of the corner
    # and in the block's shadow on the other. Sources a point is only near share one partner per
    # plane (a ceiling point a centimetre from a wall is near several of the wall's elements)
    facing = h.normal[touches.element] * (1.0 - 2.0 * touches.side)[:, None]
    plane = np.round(np.column_stack([facing * 1e3, np.einsum("nc,nc->n", facing, touches.where)
                                      / (PLANE_GAP * tol)])).astype(np.int64)
    plane_id = np.unique(plane, axis=0, return_inverse=True)[1].reshape(-1)
    pair = touches.point * (int(touches.element.max()) + 1) + touches.element
    only_near = ~np.isin(pair, pair[touches.share == 0])
    key = np.stack([touches.point, np.where(only_near, -1 - plane_id, touches.element)], axis=1)
    group = np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)
    order = np.lexsort((touches.weight, group))  # by group, then weight
    last = np.append(group[order][1:] != group[order][:-1], True)
    best = order[last]  # each group's largest weight, groups in order
    owner = touches.point[best]
    q_irr, q_rho, q_emit, q_pos, q_nrm, q_touch = gather_partners(touches.where[best], touches.inside[best],
                                                                  touches.element[best], touches.side[best])
    # every coupled record: (node, weight, radiosity the gather read, target node); a point's go to
    # its partners
    node, target = [touches.point], [n_pts + group]
    weight, read, share = [touches.weight], [touches.radiosity], [touches.share]
    # a partner's touches go to its owner or the owner's other partners, on the touched plane
    members = np.argsort(owner, kind="stable")  # partners sorted by owner
    start = np.searchsorted(owner[members], np.arange(n_pts + 1))
    pos_all = np.concatenate([points, q_pos])
    nrm_all = np.concatenate([normals, q_nrm])
    if len(q_touch.point):
        r_owner = owner[q_touch.point]
        r_normal = h.normal[q_touch.element] * (1.0 - 2.0 * q_touch.side)[:, None]
        width = int((start[r_owner + 1] - start[r_owner]).max()) + 1
        slot = np.arange(width)
        partner_at = start[r_owner][:, None] + slot[None, :] - 1  # slot 0 is the owner itself
        valid = slot[None, :] < (start[r_owner + 1] - start[r_owner] + 1)[:, None]
        cand = np.where(slot[None, :] == 0, r_owner[:, None],
                        n_pts + members[np.clip(partner_at, 0, max(len(members) - 1, 0))])
        on_plane = (np.abs(np.einsum("rc,rmc->rm", r_normal, pos_all[cand] - q_touch.where[:, None, :]))
                    < PLANE_GAP * tol) & (np.einsum("rc,rmc->rm", r_normal, nrm_all[cand]) > PLANE_COS)
        on_plane &= valid & (cand != (n_pts + q_touch.point)[:, None])
        hit = on_plane.any(axis=1)
        node.append(n_pts + q_touch.point[hit])
        target.append(cand[np.arange(len(cand)), np.argmax(on_plane, axis=1)][hit])
        weight.append(q_touch.weight[hit])
        read.append(q_touch.radiosity[hit])
        share.append(q_touch.share[hit])
    node, target, weight, read, share = (np.concatenate(x) for x in (node, target, weight, read, share))
    # what each node gathers from everything but its coupled touches
    e_all = np.concatenate([irr, q_irr])
    rho_all = np.concatenate([rho, q_rho])
    emit_all = np.concatenate([emit, q_emit])
    open_part = e_all.copy()
    np.add.at(open_part, node, -((1.0 - share) * weight)[:, None] * read)
    b = np.pi * emit_all + rho_all * e_all
    for _ in range(SWEEPS):
        coupled = open_part.copy()
        np.add.at(coupled, node, ((1.0 - share) * weight)[:, None] * b[target])
        b = np.pi * emit_all + rho_all * coupled
    return np.maximum(coupled[:n_pts], 0.0)
