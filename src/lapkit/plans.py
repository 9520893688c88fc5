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


class PlansInForce:
    """The last ``keep`` plans ``(s_nodes (N+1,), states (N+1, NX), inputs (N, NU))``."""

    def __init__(self, reference, keep: int = 3) -> None:
        self.reference = reference
        self.plans: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=keep)

    def push(self, s_nodes, states, inputs) -> None:
        """A new plan, now the newest (the same arrays pushed again are not duplicated)."""
        if self.plans and self.plans[0][0] is s_nodes:
            return
        self.plans.appendleft((np.asarray(s_nodes, float), np.asarray(states, float),
                               np.asarray(inputs, float)))

    def clear(self) -> None:
        self.plans.clear()

    def __len__(self) -> int:
        return len(self.plans)

    def _covering(self, s: np.ndarray, plans):
        free = np.ones(len(s), dtype=bool)
        for plan_s, plan_x, plan_u in plans:
            mask = free & (s >= plan_s[0]) & (s <= plan_s[-1])
            if np.any(mask):
                yield mask, plan_s, plan_x, plan_u
                free &= ~mask
        yield free, None, None, None

    def states_at(self, s, *, use_plans: bool = True) -> np.ndarray:
        """States (n, NX) at ``s`` (``use_plans=False``: the reference's)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty((len(s), NX))
        for mask, plan_s, plan_x, _ in self._covering(s, self.plans if use_plans else ()):
            if not np.any(mask):
                continue
            if plan_s is None:
                out[mask] = self.reference.states_at(s[mask])
            else:
                out[mask] = np.column_stack([np.interp(s[mask], plan_s, plan_x[:, j])
                                             for j in range(NX)])
        return out

    def inputs_at(self, s, *, use_plans: bool = True) -> np.ndarray:
        """Inputs (n, NU) at ``s``: the rate of the interval that contains it."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty((len(s), NU))
        for mask, plan_s, _, plan_u in self._covering(s, self.plans if use_plans else ()):
            if not np.any(mask):
                continue
            if plan_s is None:
                out[mask] = self.reference.inputs_at(s[mask])
            else:
                idx = np.clip(np.searchsorted(plan_s, s[mask], side="right") - 1, 0,
                              len(plan_u) - 1)
                out[mask] = plan_u[idx]
        return out
