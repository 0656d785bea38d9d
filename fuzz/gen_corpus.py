#!/usr/bin/env python3
"""Regenerates the seed corpus under fuzz/corpus/<target>/ (a few dozen files per target).

Sources: the golden vectors of protocol/tests/golden.rs, libcsp's CFP vectors in
protocol/tests/data/csp/ (cfp_reassembly; `fuzz/gen_corpus.py --cfp-only` writes just those)
and lines of a real candump log
written by the loop (`cargo run --release -p hil -- run --minutes 1 --out /tmp/x --no-plots`
gives /tmp/x/bus.log; out/mpc/bus.log is one too). Usage:

    fuzz/gen_corpus.py [path/to/bus.log]

The byte layouts are those documented at the top of each fuzz target. File names are the
SHA-1 of the contents, as libFuzzer names what it adds, so rerunning is idempotent.
"""
import hashlib
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORPUS = ROOT / "fuzz" / "corpus"


def put(target, data: bytes):
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / hashlib.sha1(data).hexdigest()).write_bytes(data)


def frame(text):
    """'030#00112233...' -> (id, bytes)."""
    i, d = text.split("#", 1)
    return int(i, 16), bytes.fromhex(d)


def cfp_reassembly():
    """cfp_reassembly: [ctl0] + 14-byte records [ctl, id0..id3, dt, d0..d7], one file per
    receive scenario of libcsp's vectors (each with 2 and 4 buffers), plus whole packets."""
    import json
    for version in (1, 2):
        doc = json.loads((ROOT / f"protocol/tests/data/csp/cfp_v{version}.json").read_text())
        for n, case in enumerate(doc["rx_cases_7b6190b8_reverted"]):
            body, wait = b"", 0
            for e in case["events"]:
                if "advance_ms" in e:
                    wait += e["advance_ms"]
                    continue
                fid, data = int(e["frame"]["id"], 16), bytes.fromhex(e["frame"]["data"])
                body += bytes([len(data)]) + fid.to_bytes(4, "little") + bytes([min(wait // 8, 255)])
                body += data.ljust(8, b"\0")
                wait = 0
            pool = 1 if n % 2 else 3
            put("cfp_reassembly", bytes([(version - 1) | pool << 1]) + body)
        # Whole packets of 0, 9, 30 and 256 bytes, to broadcast and not, then a collision.
        whole = b""
        for length, dst in ((0, 2), (9, 255), (30, 5), (256, 1)):
            d = bytes([length & 0xFF, length >> 8, 1, dst, 0x94, 0x0A, 0, 0])
            whole += bytes([0x20, 0, 0, 0, 0, 0]) + d
        put("cfp_reassembly", bytes([version - 1]) + whole)
        put("cfp_reassembly", bytes([(version - 1) | 2]) + whole + whole)


def main():
    cfp_reassembly()
    if "--cfp-only" in sys.argv[1:]:
        return
    log = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "out" / "mpc" / "bus.log"
    golden = re.findall(r'"([0-9A-Fa-f]{3}#[0-9A-Fa-f]{16})"', (ROOT / "protocol/tests/golden.rs").read_text())
    lines = []
    with open(log) as f:
        for n, line in enumerate(f):
            if n >= 4000:
                break
            lines.append(line.rstrip("\n"))
    frames = [frame(l.split()[2]) for l in lines]
    # One frame of every id in the log, several ticks apart, plus the golden vectors.
    per_id = {}
    for fid, data in frames:
        per_id.setdefault(fid, [])
        if len(per_id[fid]) < 3 and data not in per_id[fid]:
            per_id[fid].append(data)
    singles = [frame(g) for g in golden] + [(i, d) for i, ds in sorted(per_id.items()) for d in ds]

    # decode_raw: [id_lo, id_hi, data...]
    for fid, data in singles:
        put("decode_raw", fid.to_bytes(2, "little") + data)
    for fid, data in [(0x030, b"\x00" * 7), (0x7FF, bytes(8)), (0x900, bytes(8)), (0x101, bytes(9)), (0x700, b"")]:
        put("decode_raw", fid.to_bytes(2, "little") + data)

    # decode_frame: [ctl, id0..id3, data...]; ctl bit0 ext, bit1 remote, bit2 OddFrame, bits4-7 dlc
    for fid, data in singles:
        put("decode_frame", bytes([0]) + fid.to_bytes(4, "little") + data)
    for fid, data in singles[:4]:
        put("decode_frame", bytes([0x84]) + fid.to_bytes(4, "little") + data + b"\xAA")
        put("decode_frame", bytes([0x01]) + fid.to_bytes(4, "little") + data)
        put("decode_frame", bytes([0x82]) + fid.to_bytes(4, "little"))

    # checker: [max_delta, own_mask] + 11-byte records [ctl, id_lo, id_hi, d0..d7]
    def rec(fid, data, ctl=0x08):
        return bytes([ctl]) + fid.to_bytes(2, "little") + data

    plant_own = 0b0100_1110  # the plant sends Sync, Gyro, Mag, PlantHeartbeat (id::ALL order)
    flight_own = 0b1011_0001  # the flight sends DipoleCommand, FlightStatus, MpcStatus, FlightHeartbeat
    for k, start in enumerate(range(0, 30 * 16, 30)):
        window = frames[start:start + 24]
        body = b"".join(rec(i, d) for i, d in window)
        own = [0, plant_own, flight_own][k % 3]
        put("checker", bytes([4, own]) + body)
    window = frames[100:140]
    # Faults: a lost frame (skip), a duplicate, a corrupted CRC, a short frame, an extended id,
    # a remote frame, a resync, and a frame whose CRC the target fixes up.
    faulty = []
    for n, (i, d) in enumerate(window):
        if n == 3:
            continue
        faulty.append(rec(i, d))
        if n == 5:
            faulty.append(rec(i, d))
        if n == 8:
            faulty.append(rec(i, bytes([d[0] ^ 1]) + d[1:]))
        if n == 11:
            faulty.append(rec(i, d, ctl=0x07))
        if n == 14:
            faulty.append(rec(i, d, ctl=0x18))
        if n == 17:
            faulty.append(rec(i, d, ctl=0x28))
        if n == 20:
            faulty.append(rec(i, d, ctl=0x88))
        if n == 23:
            faulty.append(rec(i, d[:2] + b"\x05" + d[3:], ctl=0x48))
    for md in (1, 4, 14):
        put("checker", bytes([md, 0]) + b"".join(faulty))

    # candump_line: single lines, real and edge cases.
    for l in lines[:12] + [l for l in lines if " 70" in l][:4]:
        put("candump_line", l.encode())
    for l in [
        "(1436509052.249713) vcan0 123#0011223344556677",
        "(0.000000) can0 01ABCDEF#",
        "(0.000000) can0 007#R2",
        "(0.000000) can0 1FFFFFFF#R",
        "(12.5) vcan0 7ff#deadbeef",
        "(1.000000) vcan0 030#00 extra",
        "(1.000000) vcan0 030##00",
        "(1.000000) vcan0 800#00",
        "(18446744073709551615.999999) x 000#",
        "(1.123456789) vcan0 030#00",
    ]:
        put("candump_line", l.encode())

    # candump_reader: pieces of the log, with blank lines, CRLF, a bad line, a truncated end.
    for start in range(0, 200, 25):
        put("candump_reader", ("\n".join(lines[start:start + 8]) + "\n").encode())
    chunk = lines[300:306]
    put("candump_reader", ("\r\n".join(chunk) + "\r\n").encode())
    put("candump_reader", ("\n\n".join(chunk) + "\n").encode())
    put("candump_reader", ("\n".join(chunk) + "\n" + chunk[0][:20]).encode())
    put("candump_reader", ("\n".join(chunk)).encode())
    put("candump_reader", ("\n".join(chunk[:3]) + "\ngarbage here\n" + "\n".join(chunk[3:]) + "\n").encode())
    put("candump_reader", "\n".join(chunk[:3]).encode() + b"\n\xff\xfe\n" + "\n".join(chunk[3:]).encode() + b"\n")


if __name__ == "__main__":
    main()
