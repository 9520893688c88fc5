"""A corpus of broken and foreign files built from the shipped test data: `lapkit info` and
`lapkit ingest` exit 0, or 2 with one line naming the file; no traceback; nothing written on
failure."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import pytest

FOREIGN = Path(__file__).resolve().parents[1] / "data" / "foreign"


def _cut(src: Path, dst: Path, fraction: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def _corpus(written, tmp: Path) -> dict[str, Path]:
    c: dict[str, Path] = {}
    c["mcap_half"] = _cut(written["mcap"], tmp / "half.mcap", 0.5)
    c["mcap_magic_only"] = _cut(written["mcap"], tmp / "magic.mcap", 8 / written["mcap"].stat()
                                .st_size)
    bad = bytearray(written["mcap"].read_bytes())
    bad[200:400] = b"\xff" * 200
    (tmp / "smashed.mcap").write_bytes(bytes(bad))
    c["mcap_smashed"] = tmp / "smashed.mcap"
    c["bag_half"] = _cut(written["bag"], tmp / "half.bag", 0.5)
    c["bag_header_only"] = _cut(written["bag"], tmp / "head.bag", 13 / written["bag"].stat()
                                .st_size)
    for name in ("no_storage", "bad_yaml"):
        folder = tmp / f"{name}_ros2"
        shutil.copytree(written["ros2_sqlite3"], folder)
        c[f"ros2_{name}"] = folder
    for p in c["ros2_no_storage"].glob("*.db3"):
        p.unlink()
    (c["ros2_bad_yaml"] / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    db3 = next(written["ros2_mcap"].parent.glob("run_ros2/*.db3"))
    folder = tmp / "cut_db3_ros2"
    shutil.copytree(written["ros2_sqlite3"], folder)
    _cut(db3, folder / db3.name, 0.5)
    c["ros2_db3_half"] = folder
    c["no_metadata_folder"] = tmp / "plain_folder"
    c["no_metadata_folder"].mkdir()
    c["ncom_garbage"] = tmp / "garbage.ncom"
    c["ncom_garbage"].write_bytes(bytes(range(256)) * 40)
    c["ncom_half_packet"] = _cut(written["ncom"], tmp / "short.ncom", 36 / written["ncom"]
                                 .stat().st_size)
    c["candump_binary"] = tmp / "binary.log"
    c["candump_binary"].write_bytes(b"(1700000000.0) can0 1#00\n\x00\x01\x02\xff" * 3)
    c["candump_cut_mid_line"] = _cut(written["candump"], tmp / "cut.log", 0.5)
    c["candump_gz_cut"] = tmp / "run.log.gz"
    c["candump_gz_cut"].write_bytes(gzip.compress(written["candump"].read_bytes())[:5000])
    c["blf_cut"] = _cut(FOREIGN / "python-can" / "issue_1905.blf", tmp / "cut.blf", 0.6)
    junk = bytearray((FOREIGN / "python-can" / "issue_1905.blf").read_bytes())
    junk[150:] = b"\x55" * (len(junk) - 150)
    (tmp / "junk.blf").write_bytes(bytes(junk))
    c["blf_junk_objects"] = tmp / "junk.blf"
    c["asc_header_only"] = tmp / "head.asc"
    c["asc_header_only"].write_text("date Sat Sep 30 15:06:13.191 2017\nbase hex  timestamps "
                                    "absolute\n")
    c["trc_empty_body"] = tmp / "empty.trc"
    c["trc_empty_body"].write_text(";$FILEVERSION=2.1\n;$STARTTIME=44548.6028595139\n")
    c["text_unknown"] = tmp / "notes.txt"
    c["text_unknown"].write_text("lap 1 felt fast\n")
    c["missing"] = tmp / "does_not_exist.mcap"
    c["services_mcap"] = FOREIGN / "rosbag2" / "topics_and_services.mcap"
    c["talker_bag"] = FOREIGN / "rosbag2" / "talker_sqlite3"
    c["remote_and_error_asc"] = FOREIGN / "python-can" / "logfile.asc"
    return c


#: case -> what `lapkit info` says: 0 and a warning's words, or 2 and the error's words
INFO = {
    "mcap_half": (0, "truncated or corrupt MCAP"),
    "mcap_magic_only": (2, "truncated or corrupt MCAP, no message readable"),
    "mcap_smashed": (2, "crc validation failed"),
    "bag_half": (2, "Bag index looks damaged"),
    "bag_header_only": (2, "reindex"),
    "ros2_no_storage": (2, "database files are missing"),
    "ros2_bad_yaml": (2, "Could not load YAML"),
    "ros2_db3_half": (2, "database disk image is malformed"),
    "no_metadata_folder": (2, "no metadata.yaml"),
    "ncom_garbage": (2, "no valid NCOM packet"),
    "ncom_half_packet": (2, "no valid NCOM packet"),
    "candump_binary": (2, "not a CAN log lapkit reads"),
    "candump_cut_mid_line": (0, None),
    "candump_gz_cut": (0, "gzip-compressed data cut short"),
    "blf_cut": (0, "truncated or damaged BLF"),
    "blf_junk_objects": (2, "Vector BLF holds no frame"),
    "asc_header_only": (2, "Vector ASC holds no frame"),
    "trc_empty_body": (2, "cannot read PEAK TRC"),
    "text_unknown": (2, "unknown log format"),
    "missing": (2, "no such file or folder"),
    "services_mcap": (0, "cannot be decoded"),
    "talker_bag": (0, "metadata.yaml and the storage disagree"),
    "remote_and_error_asc": (0, None),
}
CASES = list(INFO)


@pytest.fixture(scope="module")
def corpus(written, tmp_path_factory):
    return _corpus(written, tmp_path_factory.mktemp("corpus"))


def _one_line_or_success(code: int, err: str, path: Path) -> None:
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        assert err.startswith("error: ") and err.count("\n") == 1, err
        assert str(path) in err, err


@pytest.mark.parametrize("case", CASES)
def test_info(case, corpus, cli):
    path = corpus[case]
    code, out, err = cli("info", path, "--json")
    _one_line_or_success(code, err, path)
    expected_code, words = INFO[case]
    assert code == expected_code, err
    if code == 2:
        assert words in err
    else:
        import json

        warnings = json.loads(out)["warnings"]
        assert (words is None and warnings == []) or any(words in w for w in warnings)


@pytest.mark.parametrize("case", CASES)
def test_ingest(case, corpus, written, cli, tmp_path):
    path = corpus[case]
    # a CAN-only file is given the navigation beside it, a navigation file its CAN
    extra = [written["ncom"]] if case.startswith(("candump", "blf", "asc", "trc")) else []
    out = tmp_path / "out" / "s.parquet"
    code, _, err = cli("ingest", *extra, path, "--track", "thunderhill_west", "-o", out)
    _one_line_or_success(code, err, path)
    if code == 2:
        assert not out.parent.exists() or not list(out.parent.iterdir())
    else:
        assert out.exists() and out.with_suffix(".json").exists()
