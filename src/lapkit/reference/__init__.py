"""Full-lap minimum-time reference trajectory (paper section III).

>>> from lapkit.reference import compute_reference, ReferenceSettings
>>> ref, cached = compute_reference(track, vehicle, ReferenceSettings(ds_m=3.0))  # doctest: +SKIP
>>> ref.states_at([120.0, 2650.0])  # periodic interpolation               # doctest: +SKIP
"""

from lapkit.reference.build import cache_dir, compute_reference, input_hashes
from lapkit.reference.ocp import ReferenceSettings, ReferenceSolveError, solve_min_time
from lapkit.reference.result import Reference, sidecar_path

__all__ = [
    "Reference",
    "ReferenceSettings",
    "ReferenceSolveError",
    "cache_dir",
    "compute_reference",
    "input_hashes",
    "sidecar_path",
    "solve_min_time",
]
