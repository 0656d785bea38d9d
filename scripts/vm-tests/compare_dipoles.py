"""Compares the DipoleCommand (0x010) frames of two candump -L logs per tick echo.

usage: compare_dipoles.py RECORDED_LOG REPLAYED_LOG
Exit 1 unless both have the same set of ticks and identical 8-byte payloads at each.
"""
import sys


def dipoles(path):
    out, dup = {}, 0
    for line in open(path):
        p = line.split()
        if len(p) < 3 or not p[2].startswith("010#"):
            continue
        data = bytes.fromhex(p[2][4:])
        tick = data[2] | data[3] << 8
        dup += tick in out
        out[tick] = data
    return out, dup


a, da = dipoles(sys.argv[1])
b, db = dipoles(sys.argv[2])
common = sorted(set(a) & set(b))
diff = [t for t in common if a[t] != b[t]]
print(f"recorded: {len(a)} dipole commands ({da} repeated ticks), replayed: {len(b)} ({db} repeated); "
      f"{len(common)} ticks in both, {len(diff)} differ, only recorded: {len(set(a) - set(b))}, only replayed: {len(set(b) - set(a))}")
for t in diff[:5]:
    print(f"  tick {t}: recorded {a[t].hex()} replayed {b[t].hex()}")
ok = a and set(a) == set(b) and not diff
print("compare_dipoles:", "ok" if ok else "FAILED")
sys.exit(0 if ok else 1)
