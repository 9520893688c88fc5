"""``lapkit replay``: the NMPC and UKF open loop against a logged session (paper III, IV)."""

from lapkit.replay.adapter import LoggedSignals, signals_from_session
from lapkit.replay.output import output_paths, write_replay
from lapkit.replay.run import ReplayResult, ReplaySettings
from lapkit.replay.session_replay import ReplayWarning, replay_session

__all__ = ["LoggedSignals", "ReplayResult", "ReplaySettings", "ReplayWarning",
           "output_paths", "replay_session", "signals_from_session", "write_replay"]
