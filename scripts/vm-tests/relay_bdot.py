#!/usr/bin/env python3
"""A B-dot flight computer in Python on libcsp, through csp_can_node's relay mode.

    relay_bdot.py READY_FILE NODE [NODE ARGS...]

NODE is libcsp's csp_can_node (../shared/tools/libcsp/node/), started here as
`NODE ARGS relay`: it prints one `RX src=.. dst=.. sport=.. dport=.. prio=.. flags=0x.. len=..
data=HEX` line per packet it receives and sends one packet per line `dst dport prio sport HEX`
written to its stdin. This script takes the plant's Sync, Gyro, Mag and PlantHeartbeat packets
(ports 9, 10, 11, 14 of PROTOCOL.md's default plan), runs the paper's B-dot in double precision
as the reference flight software does (the same law and step rules as
docs/examples/libcsp_obc/bdot_obc.c), and answers each step with a DipoleCommand (port 8) and a
FlightStatus (port 12), a FlightHeartbeat (port 15) once a simulated second. It writes READY_FILE
once the node listens and exits 0 on the plant's Finished heartbeat (1 if the node ends first).
"""
import math, struct, subprocess, sys, os

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from golden_vectors import crc8_j1850  # noqa: E402  (the bench's independent CRC-8)

PLANT = 2
PROTOCOL_VERSION = 4
P_DIPOLE, P_SYNC, P_GYRO, P_MAG, P_STATUS, P_PHB, P_FHB = 8, 9, 10, 11, 12, 14, 15
ID = {P_SYNC: 0x020, P_GYRO: 0x030, P_MAG: 0x031, P_PHB: 0x700}
FIELD_LSB_T, TIME_LSB_S, M_MAX = 2.0 * 1e-9, 1e-4, 10.0


def crc_ok(can_id, d):
    return len(d) == 8 and d[0] == crc8_j1850(struct.pack('<H', can_id) + d[1:])


def frame(can_id, body7):
    return bytes([crc8_j1850(struct.pack('<H', can_id) + body7)]) + body7


def round_half_away(q):
    """C's round(): halves away from zero, exactly (floor(|q| + 0.5) is not, near .5)."""
    a = abs(q)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1
    return int(r) if q >= 0 else -int(r)


class Bdot:
    """flight/core/src/bdot.rs, law "paper", no filter, max_gap_s 5."""

    def __init__(self):
        self.prev = None

    def update(self, t, b):
        if self.prev is None:
            self.prev = (t, b)
            return 0.0
        tp, bp = self.prev
        dt = t - tp
        if dt <= 0.0:
            return None  # rejected
        self.prev = (t, b)
        if dt > 5.0:
            return 0.0
        raw = [(b[0] - bp[0]) / dt, (b[1] - bp[1]) / dt, (b[2] - bp[2]) / dt]
        n = math.sqrt(raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2])
        m = -M_MAX * raw[0] / n if n > 0.0 else 0.0
        return max(-M_MAX, min(M_MAX, m))


def main():
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    ready, node_cmd = sys.argv[1], sys.argv[2:]
    node = subprocess.Popen(node_cmd + ["relay"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, bufsize=1)
    law, step = Bdot(), None
    held_mag = held_gyro = None  # (t, values, saturated)
    next_hb, hb_counter, rejected, rejected_since = -math.inf, 0, 0, False

    def send(port, prio, can_id, body7):
        node.stdin.write(f"{PLANT} {port} {prio} {port} {frame(can_id, body7).hex().upper()}\n")

    def answer():
        nonlocal step, held_mag, held_gyro, next_hb, hb_counter, rejected_since
        s, t = step, step["t"]
        if s.get("gyro") and (s["gyro"][2] or held_gyro is None):
            held_gyro = (t, s["gyro"][0], s["gyro"][1])
        if s.get("mag") and (s["mag"][2] or held_mag is None):
            held_mag = (t, s["mag"][0], s["mag"][1])
        faults = 0
        stale = held_mag is None or not (-1e-9 <= t - held_mag[0] <= 0.25 + 1e-9)
        faults |= 0x02 if stale else 0
        if (held_gyro and held_gyro[2]) or (held_mag and held_mag[2]):
            faults |= 0x04
        if rejected_since:
            faults, rejected_since = faults | 0x08, False
        valid, m = not stale, 0.0
        if valid and not (s.get("mag") and not s["mag"][2]):
            out = law.update(t, held_mag[1])
            if out is None:
                valid, faults = False, faults | 0x04
            else:
                m = out
        code = round_half_away(m / 1e-6) if valid else 0
        c = s["tick"] & 0x0F
        send(P_DIPOLE, 1, 0x010, struct.pack('<BHi', c | (0x20 if valid else 0), s["tick"], code))
        send(P_STATUS, 3, 0x100, struct.pack('<BBBHH', c, (2 if valid else 1) | 1 << 4, faults, s["tick"], 0))
        if t + 1e-9 >= next_hb:
            next_hb = t + 1.0
            word = min(rejected, 0x0FFF) | PROTOCOL_VERSION << 12
            send(P_FHB, 2, 0x701, struct.pack('<BBBHH', hb_counter, 1 if valid else 5, faults, word, s["tick"]))
            hb_counter = (hb_counter + 1) & 0x0F
        node.stdin.flush()
        step = None

    for line in node.stdout:
        if line.startswith("listening:"):
            open(ready, "w").close()
            continue
        if not line.startswith("RX "):
            continue
        f = dict(kv.split("=", 1) for kv in line.split()[1:])
        if int(f["src"]) != PLANT:
            continue
        port, d = int(f["dport"]), bytes.fromhex(f["data"])
        if port not in ID or not crc_ok(ID[port], d):
            rejected, rejected_since = rejected + 1, True
            continue
        if port == P_SYNC:
            tick, code = struct.unpack_from('<HI', d, 2)
            if step:
                answer()
            step = {"tick": tick, "t": code * TIME_LSB_S, "gf": bool(d[1] & 0x10), "mf": bool(d[1] & 0x20)}
        elif port in (P_GYRO, P_MAG):
            if step is None or d[1] & 0x0F != step["tick"] & 0x0F:
                continue
            lsb = FIELD_LSB_T if port == P_MAG else 0.002 * math.pi / 180.0
            v = [x * lsb for x in struct.unpack_from('<hhh', d, 2)]
            step["mag" if port == P_MAG else "gyro"] = (v, bool(d[1] & 0x70), bool(d[1] & 0x80))
        elif port == P_PHB and d[2] == 3:  # Finished
            if step:
                answer()
            node.stdin.close()
            node.terminate()
            node.wait()
            return 0
        if step and (not step["gf"] or "gyro" in step) and (not step["mf"] or "mag" in step):
            answer()
    print("relay_bdot: csp_can_node ended before the plant finished", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
