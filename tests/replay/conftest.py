"""A session of the shipped 800 m simulator log (ingested once per test session)."""

from __future__ import annotations

from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "thw_adaptive_muinit085.mcap"


@pytest.fixture(scope="session")
def sample_session_path(tmp_path_factory):
    from lapkit.ingest import ingest

    path = tmp_path_factory.mktemp("replay") / "muinit085.parquet"
    ingest([SAMPLE], track="thunderhill_west").write(path)
    return path
