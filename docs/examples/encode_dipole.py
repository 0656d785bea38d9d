#!/usr/bin/env python3
"""Encode the DipoleCommand (id 0x010) of one control step with cantools: counter, CRC and all.

    python3 docs/examples/encode_dipole.py TICK M_X_AM2 [--disable] [--send can0]

prints the frame as ID#HEX (the format of cansend and candump -L); --send puts it on a
SocketCAN interface with python-can. protocol/tests/test_obc_example.py checks the bytes
against the golden vectors of scripts/golden_vectors.py.
"""
import math
import pathlib
import struct
import sys

import cantools

DBC = pathlib.Path(__file__).resolve().parents[2] / "protocol" / "qli_adcs.dbc"
DIPOLE_LSB_AM2 = 1e-6
I32_MIN, I32_MAX = -(2**31), 2**31 - 1


def _crc8_table(poly=0x1D):
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_CRC8 = _crc8_table()


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (check value 0x4B)."""
    crc = 0xFF
    for b in data:
        crc = _CRC8[crc ^ b]
    return crc ^ 0xFF


assert crc8_sae_j1850(b"123456789") == 0x4B


def quantize_dipole(m_x_am2: float):
    """m_x in A m^2 -> (i32 code in 1e-6 A m^2, saturated). The protocol's rule, done here and
    not by cantools: round to nearest with halves away from zero (cantools rounds halves to
    even), clamp to the i32 range and report the clamp (cantools would refuse the value)."""
    if not math.isfinite(m_x_am2):
        raise ValueError("NaN and infinity must never reach the bus")
    q = m_x_am2 / DIPOLE_LSB_AM2
    code = int(math.copysign(math.floor(abs(q) + 0.5), q))
    clamped = min(I32_MAX, max(I32_MIN, code))
    return clamped, clamped != code


def encode_dipole(db, tick: int, m_x_am2: float, enable: bool = True) -> bytes:
    """The 8 data bytes of the DipoleCommand answering the Sync of `tick`."""
    msg = db.get_message_by_name("DipoleCommand")
    code, saturated = quantize_dipole(m_x_am2)
    signals = {
        "Crc": 0,                    # placeholder: byte 0 is computed over the other bytes
        "Counter": tick % 16,        # counter = tick mod 16, never a free-running counter
        "Saturated": int(saturated),
        "Enable": int(enable),
        "Tick": tick & 0xFFFF,       # tick echo: the Sync's tick
        "MxCmd": code if enable else 0,  # enable = 0 must carry m_x = 0
    }
    body = msg.encode(signals, scaling=False)  # raw codes: no second rounding by cantools
    # byte 0 = CRC over the CAN id as two bytes little-endian, then bytes 1..7
    signals["Crc"] = crc8_sae_j1850(struct.pack("<H", msg.frame_id) + body[1:])
    return msg.encode(signals, scaling=False)


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    tick, m_x = int(args[0], 0), float(args[1])
    db = cantools.database.load_file(str(DBC))
    data = encode_dipole(db, tick, m_x, enable="--disable" not in argv)
    print(f"010#{data.hex().upper()}")
    if "--send" in argv:
        import can  # python-can

        with can.Bus(channel=argv[argv.index("--send") + 1], interface="socketcan") as bus:
            bus.send(can.Message(arbitration_id=0x010, data=data, is_extended_id=False))


if __name__ == "__main__":
    main(sys.argv[1:])
