"""The dual solve: radiosity L B = E and importance L* Psi = R with L* = L^T.

On the leaf patches the hierarchical operator is B = E + diag(rho) K B with
K = A^-1 S, where S (gather over links between any two levels, pull = area
average, push = spread per area) is symmetric because every link carries one
throughput G for both directions. Scaling rows by A/rho gives

    M = diag(A / rho) - S          (symmetric positive definite for rho < 1)
    radiosity:  M B = (A / rho) E
    importance: M w = R,  Psi = (A / rho) w

so one preconditioned conjugate-gradient code solves both, converging in
O(sqrt(1 / (1 - rho))) iterations where Jacobi needs O(1 / (1 - rho)).
Patches with rho = 0 are not unknowns: B = E there, and their importance is
R plus what they pass on. <E, Psi> = <R, B> holds to the solve tolerance.
"""
from __future__ import annotations

import numpy as np

from .cluster import Clusters
from .hierarchy import Hierarchy
from .linking import Links
from .parallel import map_chunks

TOLERANCE = 1e-11
# the refinement rounds steer by changes of ~1e-3: their solves stop here (radiosity starting
# from the round before), and the last round's are polished to TOLERANCE
ROUND_TOLERANCE = 1e-8
MAX_ITERATIONS = 20000
PARALLEL_LINKS = 100_000  # links from which a matvec's two directions take a thread each


class Transport:
    """The operator S on the current hierarchy's leaf patches (index 2k + side for leaf k).

    Nodes are every element patch (2e + side) followed by the clusters (2 len(h) + c);
    a cluster's value is the area average of its member patches, and flux it receives
    spreads over them per area.
    """

    def __init__(self, h: Hierarchy, links: Links, cl: Clusters):
        self.leaves = h.leaves()
        rows, cols = h.ancestors(self.leaves)
        self.anc_leaf = np.concatenate([2 * rows, 2 * rows + 1])
        self.anc_node = np.concatenate([2 * cols, 2 * cols + 1])
        self.area_leaf = np.repeat(h.area[self.leaves], 2)
        self.n_elem = 2 * len(h)
        self.cl_patch = cl.member_of  # membership COO: root patch (= element patch id), cluster
        self.cl_id = cl.cluster_of
        self.n_clusters = len(cl)
        self.area_node = np.maximum(np.concatenate([np.repeat(h.area, 2), cl.area]), 1e-300)
        self.n_nodes = self.n_elem + self.n_clusters
        self.n = 2 * len(self.leaves)
        self.pi = np.where(links.i >= 0, 2 * links.i + links.si, self.n_elem - 1 - links.i)
        self.pj = np.where(links.j >= 0, 2 * links.j + links.sj, self.n_elem - 1 - links.j)
        self.G = links.G
        self.unsure = links.unsure
        self.sure = links.G - links.unsure
        self.root_patch = np.repeat(2 * h.root[self.leaves], 2) + np.tile([0, 1], len(self.leaves))
        self.root_of_node = np.repeat(2 * h.root, 2) + np.tile([0, 1], len(h))
        self.scale = None  # (n,) closure scaling of both ends of the transport (closure.close) ...
        self.unsure_scale = None  # (n,) ... and first of the unsure part of each link
        self.threads = 1  # for gather's two directions

    def _up(self, node_sums: np.ndarray) -> np.ndarray:
        """Sums over element patches -> the same sums over clusters."""
        return np.bincount(self.cl_id, weights=node_sums[self.cl_patch], minlength=self.n_clusters)

    def pull(self, x: np.ndarray) -> np.ndarray:
        """Leaf values (n,) -> area averages on every node (n_nodes,)."""
        return self.pull_sum(self.area_leaf * x) / self.area_node

    def pull_sum(self, x: np.ndarray) -> np.ndarray:
        """Leaf values (n,) -> sums over the leaves of every node (extensive quantities)."""
        el = np.bincount(self.anc_node, weights=x[self.anc_leaf], minlength=self.n_elem)
        return np.concatenate([el, self._up(el)])

    def from_roots(self, per_root_patch: np.ndarray) -> np.ndarray:
        """(2 n_roots, C) values per input-triangle patch -> (n_nodes, C): elements take
        their input triangle's, clusters the area average of their members'."""
        el = per_root_patch[self.root_of_node]
        w = self.area_node[:self.n_elem, None] * el
        cl = np.stack([self._up(w[:, c]) for c in range(el.shape[1])], 1) / self.area_node[self.n_elem:, None]
        return np.concatenate([el, cl])

    def gather(self, x: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
        """Irradiance-like flux per patch (n_nodes,): sum over links of G (or `weight`) * pulled x
        (the two directions on two threads when there are many links; the same sums either way)."""
        xb = self.pull(x)
        w = self.G if weight is None else weight

        def one_way(_, ends, _gen):
            to, src = ends
            return np.bincount(to, weights=w * xb[src], minlength=self.n_nodes)

        threads = self.threads if len(self.G) >= PARALLEL_LINKS else 1
        there, back = map_chunks(one_way, [(self.pi, self.pj), (self.pj, self.pi)], None, threads)
        return there + back

    def push(self, flux: np.ndarray) -> np.ndarray:
        """Flux received by nodes (n_nodes,) -> irradiance at the leaves (n,)."""
        e = flux / self.area_node
        from_clusters = np.bincount(self.cl_patch, weights=e[self.n_elem:][self.cl_id], minlength=self.n_elem)
        return (np.bincount(self.anc_leaf, weights=e[:self.n_elem][self.anc_node], minlength=self.n)
                + from_clusters[self.root_patch])

    def push_apply(self, x: np.ndarray) -> np.ndarray:
        """Irradiance (n,) at the leaves from x (n,), with the unsure part's scaling if set."""
        if self.unsure_scale is None:
            return self.push(self.gather(x))
        u = self.unsure_scale
        return self.push(self.gather(x, self.sure)) + u * self.push(self.gather(u * x, self.unsure))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """S x for one channel (n,), with the closure's scalings if set: D (S - U + D_u U D_u) D."""
        if self.scale is None:
            return self.area_leaf * self.push_apply(x)
        return self.scale * self.area_leaf * self.push_apply(self.scale * x)

    def irradiance(self, b: np.ndarray) -> np.ndarray:
        """(n, C) irradiance at leaf patches from radiosity b (n, C)."""
        return self.apply_each(b) / np.maximum(self.area_leaf, 1e-300)[:, None]

    def finish(self, b: np.ndarray):
        """After the last solve: keep the leaves' irradiance from the solution b (n, C) as
        ``solved_irradiance`` and drop the link arrays, the bake's largest (24 bytes a link,
        0.5 GB at 22M links), which the final gather and later gathers do not need."""
        self.solved_irradiance = self.irradiance(b)
        self.pi = self.pj = self.G = self.sure = self.unsure = None

    def apply_each(self, b: np.ndarray) -> np.ndarray:
        return np.stack([self.apply(b[:, c]) for c in range(b.shape[1])], 1)


def _cg(apply_m, diag, rhs, x0, check=None, tolerance=TOLERANCE):
    """Jacobi-preconditioned CG for one SPD system; returns (x, iterations, relative residual)."""
    x = x0.copy()
    r = rhs - apply_m(x)
    norm_b = np.linalg.norm(rhs)
    if norm_b == 0:
        return np.zeros_like(rhs), 0, 0.0
    z = r / diag
    p = z.copy()
    rz = r @ z
    it = 0
    # converge in the preconditioned norm: rows with a huge diagonal (nearly black patches,
    # A / rho) would otherwise dominate the plain residual and leave the others inexact
    norm_pb = np.sqrt(max(rhs @ (rhs / diag), 1e-300))
    res = np.sqrt(max(rz, 0.0)) / norm_pb
    while res > tolerance and it < MAX_ITERATIONS:
        q = apply_m(p)
        pq = p @ q
        if not pq > 0:  # lost positive definiteness (rho >= 1 would do it); stop, never diverge
            break
        alpha = rz / pq
        x += alpha * p
        r -= alpha * q
        it += 1
        if check is not None and it % 8 == 0:
            check()  # cancellation stays responsive during long stiff solves
        z = r / diag
        rz_new = r @ z
        res = np.sqrt(max(rz_new, 0.0)) / norm_pb
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, it, res


def solve_radiosity(t: Transport, rho: np.ndarray, emitted: np.ndarray, guess=None, check=None,
                    tolerance=TOLERANCE, threads: int = 1):
    """B (n, C) from emitted radiosity E (n, C) and reflectance rho (n, C) on leaf patches."""
    return solve_dual(t, rho, emitted, None, guess, None, check, tolerance, threads)[:2]


def solve_importance(t: Transport, rho: np.ndarray, detector: np.ndarray, guess=None, check=None,
                     tolerance=TOLERANCE, threads: int = 1):
    """Psi (n, C) from detector values R (n,) on leaf patches: L^T Psi = R per channel
    (guess: Psi solved on the same hierarchy to a looser tolerance)."""
    return solve_dual(t, rho, None, detector, None, guess, check, tolerance, threads)[2:]


def solve_dual(t: Transport, rho, emitted, detector, guess_b=None, guess_psi=None, check=None, tolerance=TOLERANCE,
               threads: int = 1):
    """(B, B's stats, Psi, Psi's stats): radiosity from emitted (n, C) and importance from
    detector (n,), either None to skip; every channel of both is one CG, run on `threads`."""
    channels = rho.shape[1]
    tasks = ([("b", c) for c in range(channels)] if emitted is not None else []) + \
        ([("psi", c) for c in range(channels)] if detector is not None else [])

    def run(k, task, _gen):
        kind, c = task
        if kind == "b":
            return _radiosity_channel(t, rho[:, c], emitted[:, c], None if guess_b is None else guess_b[:, c],
                                      check, tolerance)
        return _importance_channel(t, rho[:, c], detector, None if guess_psi is None else guess_psi[:, c],
                                   check, tolerance)

    done = map_chunks(run, tasks, None, threads)
    b = psi = None
    if emitted is not None:
        b = np.stack([x for x, _ in done[:channels]], 1)
    if detector is not None:
        psi = np.stack([x for x, _ in done[-channels:]], 1)
    stats_b = [s for (kind, _), (_, s) in zip(tasks, done) if kind == "b"]
    stats_p = [s for (kind, _), (_, s) in zip(tasks, done) if kind == "psi"]
    return b, stats_b, psi, stats_p


def _system(t: Transport, rho_c):
    """The unknowns (rho > 0), the diagonal A / rho and M x for one channel."""
    unknown = rho_c > 0
    d = np.where(unknown, t.area_leaf / np.where(unknown, rho_c, 1.0), 1.0)

    def apply_m(x):
        xu = np.where(unknown, x, 0.0)
        return np.where(unknown, d * xu - t.apply(xu), 0.0)

    return unknown, d, apply_m


def _radiosity_channel(t, rho_c, emitted_c, guess_c, check, tolerance):
    unknown, d, apply_m = _system(t, rho_c)
    fixed = np.where(unknown, 0.0, emitted_c)
    rhs = np.where(unknown, d * emitted_c + t.apply(fixed), 0.0)
    x0 = np.where(unknown, guess_c if guess_c is not None else emitted_c, 0.0)
    x, it, res = _cg(apply_m, d, rhs, x0, check, tolerance)
    return np.where(unknown, x, emitted_c), (it, res)


def _importance_channel(t, rho_c, detector, guess_c, check, tolerance):
    unknown, d, apply_m = _system(t, rho_c)
    rhs = np.where(unknown, detector, 0.0)
    w0 = rhs / d if guess_c is None else np.where(unknown, guess_c / d, 0.0)
    w, it, res = _cg(apply_m, d, rhs, w0, check, tolerance)
    w = np.where(unknown, w, 0.0)
    return np.where(unknown, d * w, detector + t.apply(w)), (it, res)
