"""Progress events and cancellation at every stage; the solver runs from a worker thread."""
import threading

import numpy as np
import pytest

from scenes import Builder, camera, vertex_points
from solver import CancelToken, Cancelled, Settings, bake


def small_scene():
    b = Builder().box((0, 0, 0), (1, 1, 1), n=2, rho=(0.6, 0.5, 0.4))
    b.grid((0.4, 0.4, 0.99), (0, 0.2, 0), (0.2, 0, 0), n=1, rho=(0, 0, 0), emit=(10.0, 10.0, 10.0))
    return b.scene(detectors=[camera((0.5, 0.1, 0.5), (0.5, 0.9, 0.5), res=(32, 32))])


@pytest.mark.parametrize("stage", ["export", "detector", "direct", "link", "refine", "gather"])
def test_cancel_at_every_stage(stage):
    s = small_scene()
    token = CancelToken()

    def on_event(e):
        if e.stage == stage:
            token.cancel()

    with pytest.raises(Cancelled):
        bake(s, vertex_points(s), Settings(), on_event=on_event, cancel=token)


def test_runs_in_a_worker_thread_with_ordered_progress():
    s = small_scene()
    events, out = [], {}

    def work():
        out["r"] = bake(s, vertex_points(s), Settings(), on_event=events.append)

    th = threading.Thread(target=work)
    th.start()
    th.join(120)
    assert "r" in out and np.isfinite(out["r"].combined).all()
    fractions = [e.fraction for e in events]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert events[-1].kind == "DONE"
