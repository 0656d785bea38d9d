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
    # MpcStatus f=0.5, v=3.125, switched, counter 1
    show("mpc", 0x101, frame(0x101, 0x10 | 1, struct.pack('<fh', 0.5, 3125)))
