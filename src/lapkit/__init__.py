"""lapkit: offline reproduction of a hierarchical adaptive NMPC with UKF friction estimation.

The physics (vehicle, tyre, road topology) lives once in :mod:`lapkit.model`; tracks in
:mod:`lapkit.track`; vehicle parameters in :mod:`lapkit.vehicle`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lapkit")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
