"""The bake's threads (solver.parallel) and the ray caster's: work started on a pool thread
stays on it, since the other cores are running the batch's other chunks."""
import numpy as np

from solver.parallel import map_chunks, sharing_cores
from solver.visibility import RayCaster


def test_only_pool_threads_share_the_cores():
    assert not sharing_cores()
    seen = map_chunks(lambda k, c, g: sharing_cores(), [0, 1, 2], None, threads=2)
    assert seen == [True, True, True]
    # one chunk, or one thread: the caller runs it and the other cores are free
    assert map_chunks(lambda k, c, g: sharing_cores(), [0], None, threads=2) == [False]
    assert map_chunks(lambda k, c, g: sharing_cores(), [0, 1], None, threads=1) == [False, False]
    # a batch started inside a pool chunk runs in that chunk's thread, still sharing
    nested = map_chunks(lambda k, c, g: map_chunks(lambda k2, c2, g2: sharing_cores(), [0, 1], None, 2),
                        [0, 1], None, threads=2)
    assert nested == [[True, True], [True, True]]
    assert not sharing_cores()


class _CountingPool:
    def __init__(self, pool):
        self.pool, self.calls = pool, 0

    def map(self, fn, items):
        self.calls += 1
        return self.pool.map(fn, items)


def test_ray_caster_splits_a_batch_only_for_a_caller_alone_on_the_cores():
    """A floor under a plate: 20k segments, half of them through the plate. From the main
    thread the batch is split over the caster's threads; from the bake's pool threads each
    chunk casts its own rays (handing them on made the Cornell gather 16 % slower), and the
    answers are the same."""
    v = np.array([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]], float)
    caster = RayCaster(v, np.array([[0, 1, 2], [0, 2, 3]]), threads=2)
    pool = _CountingPool(caster._pool)
    caster._pool = pool
    rng = np.random.default_rng(0)
    n = 20000
    a = np.column_stack([rng.uniform(-3, 3, (n, 2)), np.zeros(n)])
    b = a + np.array([0.0, 0.0, 1.0])
    through = (np.abs(a[:, 0]) < 1) & (np.abs(a[:, 1]) < 1)
    alone = caster.visible(a, b)
    assert pool.calls == 1
    np.testing.assert_array_equal(alone, ~through)
    parts = map_chunks(lambda k, span, g: caster.visible(a[slice(*span)], b[slice(*span)]),
                       [(0, n // 2), (n // 2, n)], None, threads=2)
    assert pool.calls == 1
    np.testing.assert_array_equal(np.concatenate(parts), alone)
    caster._pool = pool.pool
    caster.close()
