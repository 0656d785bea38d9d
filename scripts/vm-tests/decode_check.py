"""Decodes a candump -L log with the project's DBC (cantools) and checks it against truth.csv.

usage: decode_check.py DBC CANDUMP_LOG TRUTH_CSV

Every frame must decode (known id, 8 bytes) and carry a good CRC-8/SAE-J1850 over the id (two
bytes little-endian) and bytes 1..7; each Sync's time must be tick * 0.1 s; the gyro frame of
step k (matched to its sync by the counter) must equal the truth rate at t_k within half an LSB
(the encoder rounds to nearest).
Prints figures; exit 1 on a failure.
"""
import csv
import os
import sys

import cantools

# The bitwise CRC written from PROTOCOL.md for the golden vectors (independent of the Rust code).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from golden_vectors import crc8_j1850  # noqa: E402


def read_log(path):
    frames = []
    for line in open(path):
        parts = line.split()
        if len(parts) < 3 or not parts[0].startswith("("):
            continue
        ident, _, data = parts[2].partition("#")
        frames.append((int(ident, 16), bytes.fromhex(data), len(ident) == 8))
    return frames


def main():
    dbc, log, truth = sys.argv[1:4]
    db = cantools.database.load_file(dbc)
    frames = read_log(log)
    assert crc8_j1850(b"123456789") == 0x4B
    bad, counts = [], {}
    tick = None
    gyro = {}
    sync_time_err = 0.0
    for ident, data, ext in frames:
        try:
            if ext:
                raise ValueError("29-bit id")
            msg = db.get_message_by_frame_id(ident)
            sig = msg.decode(data, decode_choices=False)
            if len(data) != 8:
                raise ValueError(f"dlc {len(data)}")
            if crc8_j1850(bytes([ident & 0xFF, ident >> 8]) + data[1:]) != data[0]:
                raise ValueError("bad CRC")
        except Exception as e:  # noqa: BLE001 - any failure to decode counts
            bad.append((hex(ident), data.hex(), str(e)))
            continue
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if msg.name == "Sync":
            tick = sig["Tick"]
            sync_time_err = max(sync_time_err, abs(sig["Time"] - tick * 0.1))
        elif msg.name == "Gyro" and tick is not None and sig["Counter"] == tick % 16:
            gyro[tick] = (sig["RateX"], sig["RateY"], sig["RateZ"])
    print(f"frames: {len(frames)}, decoded: {sum(counts.values())}, failed: {len(bad)}")
    print("per message: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    for b in bad[:5]:
        print("  not decoded:", b)
    ok = not bad and frames
    if sync_time_err > 1e-4 + 1e-9:
        print(f"sync time differs from tick*0.1 s by up to {sync_time_err} s")
        ok = False
    lsb = 0.002
    worst, n, missing = 0.0, 0, 0
    for row in csv.DictReader(open(truth)):
        t = float(row["t_s"])
        k = round(t / 0.1)
        if abs(k * 0.1 - t) > 1e-6:
            continue
        if k not in gyro:
            missing += 1
            continue
        w = [float(row[c]) for c in ("wx_deg_s", "wy_deg_s", "wz_deg_s")]
        for g, x in zip(gyro[k], w):
            worst = max(worst, abs(g - x))
        n += 1
    print(f"gyro vs truth: {n} rows compared, {missing} without a gyro frame (the final row has no step), "
          f"worst |gyro - truth| = {worst:.6f} deg/s = {worst / lsb:.3f} LSB")
    if n == 0 or worst > 0.5 * lsb * (1 + 1e-9) or missing > 1:
        ok = False
    print("decode_check:", "ok" if ok else "FAILED")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
