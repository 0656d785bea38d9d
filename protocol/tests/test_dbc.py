"""The DBC and the Rust definitions agree, checked with an independent decoder (cantools).

Frames encoded by the Rust crate (examples/dbc_vectors.rs) are decoded with cantools from
protocol/qli_adcs.dbc; every signal must give the physical value the Rust side meant, within
1e-9 relative (float formatting), and the DBC must describe exactly the ids the crate knows.
"""
import json, os, subprocess, pathlib
import cantools
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "protocol" / "qli_adcs.dbc"


def vectors(count=800, seed=7):
    out = subprocess.run(
        ["cargo", "run", "-q", "-p", "protocol", "--example", "dbc_vectors", "--", str(count), str(seed)],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def test_dbc_covers_every_frame_with_dlc_8(db):
    ids = {m.frame_id for m in db.messages}
    assert ids == {0x010, 0x020, 0x030, 0x031, 0x100, 0x101, 0x700, 0x701}
    for m in db.messages:
        assert m.length == 8, m.name
        assert not m.is_extended_frame
        assert m.senders, m.name
        for s in m.signals:
            assert s.receivers, (m.name, s.name)


@pytest.mark.parametrize("seed", [1, 2])
def test_rust_frames_decode_to_the_same_values(db, seed):
    vs = vectors(seed=seed)
    assert len(vs) == 800
    seen = set()
    for v in vs:
        msg = db.get_message_by_frame_id(v["id"])
        assert msg.name == v["name"]
        decoded = msg.decode(bytes.fromhex(v["data"]), decode_choices=False, scaling=True)
        assert set(decoded) == set(v["signals"]), (v["name"], set(decoded) ^ set(v["signals"]))
        for name, want in v["signals"].items():
            got = decoded[name]
            assert got == pytest.approx(want, rel=1e-9, abs=1e-9), (v["name"], name, v["data"])
        seen.add(v["name"])
    assert len(seen) == 8
