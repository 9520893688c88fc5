"""The plans in force: what the low level follows at the current s (paper III-C).

"The command sent to the vehicle is interpolated from the most recent optimal solution based
upon the current path distance, s." A new plan starts at the lookahead point, about 50 ms
ahead of the car, so until the car gets there the previous plan is the one that covers it.
Plans are therefore kept newest first and each ``s`` is served by the newest plan that covers
it, else by the reference: states linear in ``s``, inputs (rates) piecewise constant on each
interval.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from lapkit.model import NU, NX


def interp_rows(grid: np.ndarray, table: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rows of ``table`` (one per ``grid`` point) linearly interpolated at ``s`` (inside the
    grid; outside it the end rows): np.interp of every column with one index search."""
    i = np.clip(np.searchsorted(grid, s, side="right") - 1, 0, len(grid) - 2)
    g0 = grid[i]
    f = np.clip((s - g0) / (grid[i + 1] - g0), 0.0, 1.0)[:, None]
    lo = table[i]
    return lo + f * (table[i + 1] - lo)


class PlansInForce:
    """The last ``keep`` plans ``(s_nodes (N+1,), states (N+1, NX), inputs (N, NU))``;
    ``reference`` gives ``states_at(s)`` and ``inputs_at(s)`` where no plan covers ``s`` (a
    :class:`lapkit.road.RoadSampler` with a reference, or the reference itself)."""

    def __init__(self, reference, keep: int = 3) -> None:
        self.reference = reference
        self.plans: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=keep)

    def push(self, s_nodes, states, inputs) -> None:
        """A new plan, now the newest (the same arrays pushed again are not duplicated)."""
        if self.plans and self.plans[0][0] is s_nodes:
            return
        self.plans.appendleft((np.asarray(s_nodes, float), np.asarray(states, float),
                               np.asarray(inputs, float)))

    def _covering(self, s: np.ndarray, plans):
        free = np.ones(len(s), dtype=bool)
        for plan in plans:
            mask = free & (s >= plan[0][0]) & (s <= plan[0][-1])
            if np.any(mask):
                yield mask, plan
                free &= ~mask
        yield free, None

    def _sample(self, s, use_plans: bool, width: int, from_reference, from_plan) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty((len(s), width))
        for mask, plan in self._covering(s, self.plans if use_plans else ()):
            if np.any(mask):
                out[mask] = from_reference(s[mask]) if plan is None else from_plan(s[mask], *plan)
        return out

    def states_at(self, s, *, use_plans: bool = True) -> np.ndarray:
        """States (n, NX) at ``s``, linear between the nodes (``use_plans=False``: the
        reference's)."""
        def linear(sv, plan_s, plan_x, _):
            return interp_rows(plan_s, plan_x, sv)

        return self._sample(s, use_plans, NX, self.reference.states_at, linear)

    def inputs_at(self, s, *, use_plans: bool = True) -> np.ndarray:
        """Inputs (n, NU) at ``s``: the rate of the interval that contains it."""
        def held(sv, plan_s, _, plan_u):
            idx = np.clip(np.searchsorted(plan_s, sv, side="right") - 1, 0, len(plan_u) - 1)
            return plan_u[idx]

        return self._sample(s, use_plans, NU, self.reference.inputs_at, held)
