"""The online adaptive NMPC (paper section III) as a library."""

from lapkit.nmpc.controller import Nmpc, PlanResult
from lapkit.nmpc.problem import NmpcProblem
from lapkit.nmpc.settings import (
    PRESETS,
    NmpcSettings,
    NmpcWeights,
    SolverConfig,
    solver_config,
)

__all__ = ["PRESETS", "Nmpc", "NmpcProblem", "NmpcSettings", "NmpcWeights", "PlanResult",
           "SolverConfig", "solver_config"]
