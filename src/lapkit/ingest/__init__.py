"""From raw logs to one tidy session table: ``ingest(paths, track=...) -> Session``."""

from lapkit.ingest.laps import track_turns
from lapkit.ingest.mapping import DEFAULT_MAPPING, load_mapping
from lapkit.ingest.session import SCHEMA, Session, ingest

__all__ = ["DEFAULT_MAPPING", "SCHEMA", "Session", "ingest", "load_mapping", "track_turns"]
