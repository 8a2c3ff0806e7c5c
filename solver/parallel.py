"""Independent chunks of one batch of numpy work, on the bake's threads.

numpy's array loops and embree's queries release the GIL, so two threads working on chunks of
a batch keep both cores busy; without them the bake ran on one core between two-thread ray
casts (embree was ~14 % of the wall time). Every chunk draws from a generator of its own,
seeded before any chunk runs, and results come back in chunk order: a bake is the same for a
seed whatever the timing and the number of threads. Work started from inside a chunk runs in
that chunk's thread (no pool waits on itself).
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

_state = threading.local()  # .inside: this thread is running a chunk; .pooled: on a pool thread
_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    with _pools_lock:
        if threads not in _pools:
            _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="radiosity-chunk")
        return _pools[threads]


def sharing_cores() -> bool:
    """Is this thread one of the pool's, running a chunk beside others? Work it starts then
    stays on it: the cores are taken (the ray caster handing each of two gather parts' rays to
    threads of its own made the gather 16 % slower than casting them in the part's thread)."""
    return getattr(_state, "pooled", False)


def spans(n: int, size: int) -> list[tuple[int, int]]:
    """[lo, hi) runs of range(n), `size` long (the last one shorter)."""
    size = max(1, int(size))
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def map_chunks(fn, chunks: list, rng: np.random.Generator | None, threads: int, on_done=None) -> list:
    """[fn(k, chunk, gen) for k, chunk in enumerate(chunks)], in order, on up to `threads`
    threads; gen is the chunk's own generator (None without rng). on_done(done, total) runs in
    the caller's thread as results arrive in order. The first exception is raised once every
    started chunk has stopped (they share the caller's arrays and ray caster)."""
    seeds = rng.integers(2 ** 63, size=len(chunks)) if rng is not None else None

    def run(k, pooled=False):
        inside, was_pooled = getattr(_state, "inside", False), getattr(_state, "pooled", False)
        _state.inside, _state.pooled = True, was_pooled or pooled
        try:
            return fn(k, chunks[k], np.random.default_rng(seeds[k]) if seeds is not None else None)
        finally:
            _state.inside, _state.pooled = inside, was_pooled

    if threads <= 1 or len(chunks) <= 1 or getattr(_state, "inside", False):
        out = []
        for k in range(len(chunks)):
            out.append(run(k))
            if on_done is not None:
                on_done(k + 1, len(chunks))
        return out
    futures = [_pool(threads).submit(run, k, True) for k in range(len(chunks))]
    out = []
    try:
        for k, f in enumerate(futures):
            out.append(f.result())
            if on_done is not None:
                on_done(k + 1, len(chunks))
    except BaseException:
        for f in futures:
            f.cancel()
        wait(futures)
        raise
    return out
