"""The balancing behind the closure (closure.balance) on small matrices with known answers."""
import numpy as np

from solver.closure import balance


def _system(n=40, seed=0):
    """A nonnegative A with area * A symmetric (the transport's form), and its products counted."""
    rng = np.random.default_rng(seed)
    g = rng.random((n, n)) ** 4  # uneven couplings, as form factors are
    g = g + g.T
    area = rng.uniform(0.5, 2.0, n)
    a = g / area[:, None]
    calls = []
    return a, area, lambda x: calls.append(1) or a @ x, calls


def test_balance_meets_every_goal_in_few_products():
    """Rows close to the tolerance asked (1e-10 relative: the Newton steps converge
    superlinearly) in fewer products than the 60 allowed."""
    a, area, apply_a, calls = _system()
    goal = np.random.default_rng(1).uniform(0.5, 1.0, len(area))
    x = balance(np.ones(len(area)), apply_a, area, goal, limit=1e6, tol=1e-10)
    assert np.abs(x * (a @ x) / goal - 1).max() < 1e-10
    assert len(calls) < 60


def test_balance_holds_rows_at_the_limit_and_zeroes_rows_with_no_goal():
    """A row that wants more than the limit allows stays at the limit; a row whose goal is 0
    (or below) gets x = 0; every other row still meets its goal to 1e-8."""
    a, area, apply_a, _ = _system(seed=2)
    n = len(area)
    goal = np.full(n, 0.8)
    goal[0] = 50.0  # would need a scaling far above the limit
    goal[1] = -0.1  # what the sure part already covers more than
    x = balance(np.ones(n), apply_a, area, goal, limit=3.0, tol=1e-8)
    assert x[0] == 3.0 and x[1] == 0.0
    rest = np.arange(2, n)
    assert np.abs(x[rest] * (a @ x)[rest] / goal[rest] - 1).max() < 1e-8


def test_a_row_zeroed_in_a_round_before_meets_its_goal_again():
    """Rounds start from the scalings of the round before, and a leaf takes its parent's. A row
    that once had no goal (x = 0: its sure links covered it) and now has one must meet it: the
    steps are multiplicative, so a start at 0 stayed 0, and in the stiff white room the lamp
    back's leaves kept the slit's light at 0 for every later round (+2.3 % there). Tolerance
    1e-8, as in the test above."""
    a, area, apply_a, _ = _system(seed=3)
    goal = np.full(len(area), 0.8)
    start = np.ones(len(area))
    start[:5] = 0.0
    x = balance(start, apply_a, area, goal, limit=3.0, tol=1e-8)
    assert np.abs(x * (a @ x) / goal - 1).max() < 1e-8
