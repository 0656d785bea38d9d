"""`hil run --mcap` and `hil mcap`: the MCAP file holds what the run folder holds.

Read back with the `mcap` PyPI package (Foxglove's reader, independent of the Rust writer):
every channel has a JSON schema, the channel counts equal the lines of truth.csv, bus.log and
flight_status.csv, the truth and flight-status values are those of the CSV files bit for bit,
the raw frames are bus.log's bytes and stamps, and the decoded signals agree with cantools'
decoding of the same bytes through protocol/qli_adcs.dbc.
"""
import json, math, os, pathlib, subprocess, tempfile
from collections import Counter

import cantools
import pytest
from mcap.reader import make_reader

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "protocol" / "qli_adcs.dbc"


def hil_binary():
    """The `hil` binary of the test profile: $HIL_BIN/hil when test-all has set HIL_BIN (the one
    `cargo test --workspace` built), else the one `cargo test -p hil --no-run` builds, with the
    features of a test build, so it is no second build of the workspace."""
    given = os.environ.get("HIL_BIN")
    if given:
        path = pathlib.Path(given) / "hil"
        if not os.access(path, os.X_OK):
            raise RuntimeError(f"HIL_BIN={given} holds no executable hil")
        return str(path)
    out = subprocess.run(["cargo", "test", "-q", "--no-run", "-p", "hil",
                          "--message-format=json"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    for line in out.splitlines():
        m = json.loads(line)
        if (m.get("reason") == "compiler-artifact" and m["target"]["name"] == "hil"
                and m["target"]["kind"] == ["bin"] and not m["profile"]["test"]
                and m.get("executable")):
            return m["executable"]
    raise RuntimeError("cargo built no hil binary")


HIL = hil_binary()


def hil(*args, check=True):
    return subprocess.run([HIL, *args], cwd=ROOT, check=check, capture_output=True, text=True)


@pytest.fixture(scope="module")
def run():
    with tempfile.TemporaryDirectory(prefix="hil-mcap-") as tmp:
        tmp = pathlib.Path(tmp)
        out, mcap = tmp / "run", tmp / "run.mcap"
        # MPC (the default): every frame type of the protocol is on the bus.
        hil("run", "--minutes", "2", "--out", str(out), "--mcap", str(mcap), "--no-plots", "-q")
        with open(mcap, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            messages = [(ch.topic, msg.log_time, json.loads(msg.data))
                        for _, ch, msg in reader.iter_messages(log_time_order=False)]
        yield out, mcap, summary, messages


def csv_rows(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    return header, [dict(zip(header, l.split(","))) for l in lines[1:] if l]


def by_topic(messages, topic):
    return [(t, m) for top, t, m in messages if top == topic]


def test_channels_have_json_schemas_and_counts_match_the_logs(run):
    out, _, summary, messages = run
    topics = {c.id: c.topic for c in summary.channels.values()}
    for c in summary.channels.values():
        assert c.message_encoding == "json", c.topic
        schema = summary.schemas[c.schema_id]
        assert schema.encoding == "jsonschema", c.topic
        assert json.loads(schema.data)["type"] == "object"
    expected = {"/can/frames", "/truth", "/flight_status", "/can/Sync", "/can/Gyro", "/can/Mag",
                "/can/DipoleCommand", "/can/FlightStatus", "/can/MpcStatus",
                "/can/PlantHeartbeat", "/can/FlightHeartbeat"}
    assert set(topics.values()) == expected
    counts = Counter(top for top, _, _ in messages)
    stats = {topics[k]: n for k, n in summary.statistics.channel_message_counts.items()}
    assert stats == dict(counts)
    bus_lines = [l for l in (out / "bus.log").read_text().splitlines() if l.strip()]
    assert counts["/can/frames"] == len(bus_lines)
    # Every frame decodes in a run without faults: one decoded message per raw frame.
    decoded = sum(n for t, n in counts.items() if t.startswith("/can/") and t != "/can/frames")
    assert decoded == len(bus_lines)
    assert counts["/truth"] == len(csv_rows(out / "truth.csv")[1]) == 121
    assert counts["/flight_status"] == len(csv_rows(out / "flight_status.csv")[1]) == 1200
    # Written in time order.
    times = [t for _, t, _ in messages]
    assert times == sorted(times)


def test_truth_and_status_values_are_the_csv_values(run):
    out, _, _, messages = run
    for name, topic in [("truth.csv", "/truth"), ("flight_status.csv", "/flight_status")]:
        header, rows = csv_rows(out / name)
        msgs = by_topic(messages, topic)
        assert len(msgs) == len(rows)
        for row, (_, m) in zip(rows, msgs):
            assert set(m) == set(header)
            for k in header:
                try:
                    want = float(row[k])
                except ValueError:
                    assert m[k] == row[k], (name, k)
                    continue
                assert m[k] == want, (name, k, m[k], row[k])
    # The truth rows sit on bus.log's clock: t = 0 is the first Sync's stamp.
    first_sync = by_topic(messages, "/can/Sync")[0]
    assert by_topic(messages, "/truth")[0][0] == first_sync[0]


def test_raw_frames_are_bus_log_and_decode_as_cantools_does(run):
    out, _, _, messages = run
    db = cantools.database.load_file(str(DBC))
    raw = by_topic(messages, "/can/frames")
    lines = [l for l in (out / "bus.log").read_text().splitlines() if l.strip()]
    for (t, m), line in zip(raw, lines):
        stamp, iface, frame = line.split()
        can_id, data = frame.split("#")
        secs, micros = stamp.strip("()").split(".")
        assert t == int(secs) * 1_000_000_000 + int(micros) * 1000
        assert m["interface"] == iface
        assert m["id"] == int(can_id, 16)
        assert bytes(m["data"]) == bytes.fromhex(data)
    # Each decoded message follows its raw frame: compare signals with cantools'.
    checked = Counter()
    it = iter(messages)
    for top, t, m in it:
        if top != "/can/frames":
            continue
        dtop, dt, d = next(it)
        assert dt == t and dtop == "/can/" + m["name"]
        ref = db.decode_message(m["id"], bytes(m["data"]), decode_choices=False)
        assert d["counter"] == ref["Counter"]
        if m["name"] == "Gyro":
            for ax in "xyz":
                assert math.isclose(d[f"rate_{ax}_deg_s"], ref["Rate" + ax.upper()], abs_tol=1e-9)
        elif m["name"] == "Mag":
            for ax in "xyz":
                assert math.isclose(d[f"field_{ax}_t"] * 1e9, ref["Field" + ax.upper()], abs_tol=1e-6)
        elif m["name"] == "DipoleCommand":
            assert math.isclose(d["m_x_am2"], ref["MxCmd"], abs_tol=1e-9)
            assert d["tick"] == ref["Tick"]
        elif m["name"] == "Sync":
            assert math.isclose(d["time_s"], ref["Time"], abs_tol=1e-9)
            assert d["tick"] == ref["Tick"]
        elif m["name"] == "FlightStatus":
            assert d["mode_code"] == ref["Mode"] and d["faults"] == ref["Faults"]
        else:
            continue
        checked[m["name"]] += 1
    assert all(checked[n] >= 1000 for n in ["Gyro", "Mag", "DipoleCommand", "Sync", "FlightStatus"]), checked


def test_the_converter_gives_the_same_file_and_refuses_to_overwrite(run):
    out, mcap, _, _ = run
    again = out.parent / "again.mcap"
    hil("mcap", str(out), "--out", str(again))
    assert again.read_bytes() == mcap.read_bytes(), "same folder, same file"
    r = hil("mcap", str(out), "--out", str(again), check=False)
    assert r.returncode != 0 and "--force" in r.stderr


def test_the_foxglove_layout_plots_fields_the_file_has(run):
    _, _, _, messages = run
    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    fields = {}
    for top, _, m in messages:
        fields.setdefault(top, set()).update(m)
    paths = [p["value"] for c in layout["configById"].values() for p in c["paths"]]
    assert len(paths) >= 7
    for p in paths:
        topic, field = p.rsplit(".", 1)
        assert field in fields.get(topic, ()), p
    # Every panel the layout places is configured.
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
