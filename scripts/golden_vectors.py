#!/usr/bin/env python3
"""Independent derivation of the protocol's golden vectors (protocol/tests/golden.rs).

Computes the frames byte by byte from PROTOCOL.md's layout with a bitwise CRC-8/SAE-J1850
written here, not from the Rust code, so the Rust encoder is checked against a second reading
of the specification. decode_check.py (the VM's candump check) imports its CRC from here.
"""
import math, struct

def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF

def frame(can_id: int, byte1: int, payload: bytes) -> bytes:
    body = bytes([byte1]) + payload
    assert len(body) == 7
    return bytes([crc8_j1850(struct.pack('<H', can_id) + body)]) + body

def dipole(tick: int, m_x: float, enable: bool, counter: int) -> bytes:
    """DipoleCommand (0x010) from PROTOCOL.md: m_x in 1e-6 A m^2 codes rounded to nearest
    (halves away from zero), clamped to i32 with the saturated flag (bit 4) set when clamped;
    enable = bit 5; enable = 0 sends code 0."""
    q = m_x / 1e-6
    code = int(math.floor(abs(q) + 0.5)) * (1 if q >= 0 else -1)
    sat = not -2**31 <= code <= 2**31 - 1
    code = max(-2**31, min(2**31 - 1, code)) if enable else 0
    byte1 = (0x10 if sat else 0) | (0x20 if enable else 0) | (counter & 0x0F)
    return frame(0x010, byte1, struct.pack('<Hi', tick & 0xFFFF, code))

# (tick, m_x A m^2, enable, counter = tick mod 16) -> the DipoleCommand frame; also the cases
# of protocol/tests/golden.rs (dipole_cases) and docs/examples/encode_dipole.py's test.
DIPOLE_CASES = [
    (0x1234, 7.25, True, 4),          # PROTOCOL.md's example
    (17, -3.5, True, 1),              # negative m_x
    (16, 10.0, True, 0),              # exactly m_max = 10: not saturated
    (31, -10.0, True, 15),            # -m_max, counter 15
    (42, 1.2345674, True, 10),        # rounds to 1234567 codes
    (43, -0.0000026, True, 11),       # rounds to -3 codes (away from zero past the half)
    (9, 0.0, False, 9),               # safe mode: enable = 0, m_x = 0
    (65535, 3000.0, True, 15),        # beyond the i32 range: clamped, saturated
    (100, -1.0e4, True, 4),           # negative saturation
]

def dipole_vectors():
    """[(tick, m_x, enable, counter, 'ID#HEX')] for DIPOLE_CASES."""
    return [(t, m, e, c, f"010#{dipole(t, m, e, c).hex().upper()}") for t, m, e, c in DIPOLE_CASES]

# The protocol version (PROTOCOL.md's changelog, the DBC's VERSION), carried by the heartbeats
# in bits 4-7 of byte 5 above a 12-bit rejected count.
PROTOCOL_VERSION = 4

def heartbeat(can_id: int, state: int, faults: int, rejected: int, tick: int, counter: int,
              version: int = PROTOCOL_VERSION) -> bytes:
    """PlantHeartbeat (0x700) / FlightHeartbeat (0x701): the rejected count saturates at 4095."""
    word = min(rejected, 0x0FFF) | (version << 12)
    return frame(can_id, counter & 0x0F, struct.pack('<BBHH', state, faults, word, tick))

def show(name, can_id, b):
    print(f"{name}: {can_id:03X}#{b.hex().upper()}")

if __name__ == "__main__":
    assert crc8_j1850(b"123456789") == 0x4B
    # Gyro 0.1 rad/s on each axis, counter 5, fresh (flag bit 7)
    code = round(math.degrees(0.1) / 0.002)
    show("gyro", 0x030, frame(0x030, 0x80 | 5, struct.pack('<hhh', code, -code, 0)))
    # Mag (20000, -35000, 41000) nT, counter 0, fresh
    show("mag", 0x031, frame(0x031, 0x80, struct.pack('<hhh', 10000, -17500, 20500)))
    # Dipole 7.25 A m^2 enabled, tick 0x1234, counter 4
    show("dipole", 0x010, frame(0x010, 0x20 | 4, struct.pack('<Hi', 0x1234, 7_250_000)))
    # Sync tick 300, t = 30.0 s, gyro+mag follow, counter 300 & 15 = 12
    show("sync", 0x020, frame(0x020, 0x30 | 12, struct.pack('<HI', 300, 300_000)))
    # FlightStatus MpcCondition2 (4), Mpc (2), fault bit 5, tick 700, 1234 us, measuring and
    # detumbled (flag bits 5 and 6, version 4), counter 700 & 15 = 12
    show("flight status", 0x100, frame(0x100, 0x60 | 12, struct.pack('<BBHH', 4 | 2 << 4, 0x20, 700, 1234)))
    # MpcStatus f=0.5, v=3.125, switched, counter 1
    show("mpc", 0x101, frame(0x101, 0x10 | 1, struct.pack('<fh', 0.5, 3125)))
    # PlantHeartbeat Running, fault bit 3, 5 rejected, tick 10, counter 1; FlightHeartbeat Safe,
    # 5000 rejected (sent as 4095), tick 65535, counter 15; a version-0 (pre-3) PlantHeartbeat
    show("plant heartbeat", 0x700, heartbeat(0x700, 1, 0x08, 5, 10, 1))
    show("flight heartbeat", 0x701, heartbeat(0x701, 5, 0x03, 5000, 65535, 15))
    show("plant heartbeat v0", 0x700, heartbeat(0x700, 3, 0x00, 5, 600, 2, version=0))
    # DipoleCommands: negative, m_max, rounding, disabled, saturated, several counters
    for t, m, e, c, golden in dipole_vectors():
        print(f"dipole tick {t} m_x {m} enable {int(e)} counter {c}: {golden}")
