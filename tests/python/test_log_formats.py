"""CAN log formats cross-checked with python-can (an independent reader and writer of them).

* python-can writes Vector ASC, BLF, PEAK TRC and its CSV from one of our bus.logs, and
  `hil replay` of each file reports what it reports of the candump original: the same steps,
  comparisons, identical answers, frames played and not played, and no log issue.
* `hil convert` writes each format from the bus.log and python-can reads back the same frames:
  id, extended flag, data, and time stamps to the format's resolution (1 us).
"""
import json, os, pathlib, subprocess, tempfile

import can
import pytest

from test_mcap import HIL, hil

# What a replay report must share with the candump original's (wall time, the file's name,
# format, time base and lines read differ by construction).
SAME = ["steps", "compared", "identical", "matched", "mismatched", "late", "missing",
        "unreferenced", "frames_played", "records_not_played", "undecodable_played",
        "undecodable_logged", "issue_counts", "skipped", "pass", "controller"]

WRITERS = {"asc": can.ASCWriter, "blf": can.BLFWriter, "trc": can.TRCWriter, "csv": can.CSVWriter}
READERS = {"asc": can.ASCReader, "blf": can.BLFReader, "trc": can.TRCReader, "csv": can.CSVReader}


@pytest.fixture(scope="module")
def run():
    with tempfile.TemporaryDirectory(prefix="hil-formats-") as tmp:
        tmp = pathlib.Path(tmp)
        hil("run", "--controller", "bdot", "--minutes", "1", "--out", str(tmp / "run"),
            "--no-plots", "-q")
        yield tmp


def candump_messages(path):
    msgs = list(can.CanutilsLogReader(str(path)))
    assert len(msgs) > 1000
    return msgs


def replay(path, json_path):
    hil("replay", str(path), "--bus", "none", "--json", str(json_path), "-q")
    return json.loads(pathlib.Path(json_path).read_text())


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_python_can_files_replay_as_the_candump_original(run, fmt):
    original = replay(run / "run" / "bus.log", run / f"orig-{fmt}.json")
    assert original["pass"] and original["compared"] > 500, original
    path = run / f"pycan.{fmt}"
    with WRITERS[fmt](str(path)) as w:
        for m in candump_messages(run / "run" / "bus.log"):
            w.on_message_received(m)
    got = replay(path, run / f"pycan-{fmt}.json")
    assert got["format"] == fmt
    for k in SAME:
        assert got[k] == original[k], (fmt, k, got[k], original[k])
    # ASC, TRC and BLF carry their start: the report names it.
    if fmt in ("asc", "trc", "blf"):
        assert got["time_base"].startswith("relative to 2025-01-01"), got["time_base"]


@pytest.mark.parametrize("fmt", sorted(READERS))
def test_hil_convert_is_read_back_by_python_can(run, fmt):
    src = run / "run" / "bus.log"
    out = run / f"conv.{fmt}"
    r = hil("convert", str(src), str(out))
    want = candump_messages(src)
    assert f"{len(want)} records written" in r.stdout, r.stdout
    # python-can's ASC reader gives stamps from 0 unless told to add the file's date.
    kw = {"relative_timestamp": False} if fmt == "asc" else {}
    got = [m for m in READERS[fmt](str(out), **kw) if not m.is_error_frame]
    assert len(got) == len(want)
    t0w, t0g = want[0].timestamp, got[0].timestamp
    for g, w in zip(got, want):
        assert (g.arbitration_id, g.is_extended_id, bytes(g.data)) == \
               (w.arbitration_id, w.is_extended_id, bytes(w.data))
        # 1 us resolution in every format (the float sums of the readers add a few ns).
        assert abs((g.timestamp - t0g) - (w.timestamp - t0w)) < 1.1e-6, (fmt, g, w)
    # The absolute start too: to the microsecond in CSV, to the millisecond (the header's
    # resolution) in BLF, ASC and TRC.
    assert abs(t0g - t0w) < (2e-6 if fmt == "csv" else 1.1e-3), (fmt, t0g, t0w)
    # Never onto itself or over a file without --force.
    again = hil("convert", str(src), str(out), check=False)
    assert again.returncode != 0 and "exists" in again.stderr, again.stderr
    same = hil("convert", str(out), str(out), "--force", check=False)
    assert same.returncode != 0, same.stderr
