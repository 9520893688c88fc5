"""Race tracks: centreline geometry on a uniform arc-length grid, loaders and a registry.

>>> from lapkit.track import load_track
>>> t = load_track("monza")
>>> s, e, dphi = t.project(x, y, heading, sequential=True)  # doctest: +SKIP

Conventions: docs/model.md section 1; construction: section 2.
"""

from lapkit.track.flat import FlatPlane
from lapkit.track.loaders import FORMATS, load_track_file, snake_name, write_native_csv
from lapkit.track.registry import (
    DATA_DIR,
    TrackInfo,
    clear_cache,
    import_track,
    list_tracks,
    load_track,
    save_user_track,
    track_names,
    track_path,
    user_track_dir,
)
from lapkit.track.track import FIELDS, Track

__all__ = [
    "DATA_DIR",
    "FIELDS",
    "FORMATS",
    "FlatPlane",
    "Track",
    "TrackInfo",
    "clear_cache",
    "import_track",
    "list_tracks",
    "load_track",
    "load_track_file",
    "save_user_track",
    "snake_name",
    "track_names",
    "track_path",
    "user_track_dir",
    "write_native_csv",
]
