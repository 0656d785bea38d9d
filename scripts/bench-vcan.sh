#!/usr/bin/env bash
# SocketCAN benchmarks, to run where vcan0 is up: `scripts/vm-run scripts/bench-vcan.sh`
# (a VM when this kernel has no vcan). Build first, on the host:
#   cargo build --release -p plant -p flight && cargo build --release -p bus --example vcan_pingpong
# Writes $VM_OUT/vcan.bench (BENCH lines; `scripts/bench --vcan $VM_OUT` adds them to the table)
# and the candump logs it measured from.
#   1. lockstep: plant + flight as two processes on vcan0 (MPC, VM_BENCH_MINUTES, default 1), the
#      round trip per control step from the candump time stamps (Sync to the step's
#      DipoleCommand, and Sync to Sync), against a bare socket ping-pong of the same shape
#      (3 frames out, 3 back, two processes: bus/examples/vcan_pingpong.rs) in the same run;
#   2. real time (--realtime --speed 1): the jitter of the Sync period at 10 Hz and 100 Hz
#      (VM_BENCH_RT_SECONDS, default 20 s each; vm-run passes VM_* variables into the guest).
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
OUT="${VM_OUT:?run through scripts/vm-run (VM_OUT not set)}"
BIN="${HIL_BIN:-${CARGO_TARGET_DIR:-$ROOT/target}/release}"
PY="${VM_PYTHON:-python3}"
IF=vcan0 MIN="${VM_BENCH_MINUTES:-1}" RT="${VM_BENCH_RT_SECONDS:-20}"
for b in plant flight examples/vcan_pingpong; do
  [ -x "$BIN/$b" ] || { echo "bench-vcan: $BIN/$b missing: build it first (see the header)" >&2; exit 3; }
done
command -v candump >/dev/null || { echo "bench-vcan: candump (can-utils) missing" >&2; exit 3; }
B="$OUT/vcan.bench"; : >"$B"
# wait_socket, start_flight (waits for the flight's --ready-file) and start/stop_candump
# (records to tmpfs: on the shared 9p folder candump falls behind and frames are lost).
source "$ROOT/scripts/vm-tests/lib.sh"
log() { echo "bench-vcan: $*" >&2; }
# The flight process (MPC) in the background until its socket is bound; F = its pid.
flight_mpc() { start_flight "$1" --bus $IF --controller mpc --quiet; F=$FLIGHT_PID; }

# 1a. bare ping-pong (two processes), bursts of 3.
log "ping-pong baseline"
"$BIN/examples/vcan_pingpong" echo $IF & E=$!
wait_socket $E
"$BIN/examples/vcan_pingpong" ping $IF 5000 3 >>"$B" || log "ping-pong failed"
wait $E 2>/dev/null
# 1b. lockstep plant + flight.
log "lockstep MPC, $MIN simulated minutes"
start_candump $IF "$OUT/lockstep.candump.log"
flight_mpc "$OUT/lockstep.flight.err"
"$BIN/plant" --bus $IF --minutes "$MIN" --out "$OUT/lockstep" --force 2>"$OUT/lockstep.err" ||
  { log "plant failed: $(tail -n1 "$OUT/lockstep.err")"; kill $F 2>/dev/null; }
wait $F 2>/dev/null
stop_candump
# 1c. ping-pong again (same run, after the loop: a drift between the two shows noise).
"$BIN/examples/vcan_pingpong" echo $IF & E=$!
wait_socket $E
"$BIN/examples/vcan_pingpong" ping $IF 5000 3 | sed 's/vcan.ping/vcan.ping_after/' >>"$B"
wait $E 2>/dev/null

# 2. real-time jitter at 10 Hz and 100 Hz.
for hz in 10 100; do
  sc="$OUT/rt$hz.toml"
  # The integrator step must divide the control period: at 100 Hz it becomes 0.01 s.
  sed -e "s/^control_period_s *=.*/control_period_s = $("$PY" -c "print(1/$hz)")/" \
    -e "s/^integrator_step_s *=.*/integrator_step_s = $("$PY" -c "print(min(0.02, 1/$hz))")/" \
    scenarios/paper.toml >"$sc"
  log "real time, $hz Hz, $RT s"
  start_candump $IF "$OUT/rt$hz.candump.log"
  # can-utils' own bus load meter, once with its worst-case and once with exact bit stuffing,
  # to check the load computed from the frame sizes (scripts/bench, bus/benches/bus.rs).
  canbusload "$IF@125000" >"$OUT/rt$hz.canbusload" 2>&1 & CBL1=$!
  canbusload -e "$IF@125000" >"$OUT/rt$hz.canbusload-exact" 2>&1 & CBL2=$!
  flight_mpc "$OUT/rt$hz.flight.err"
  "$BIN/plant" --bus $IF --scenario "$sc" --minutes "$("$PY" -c "print($RT/60)")" --realtime --speed 1 \
    --out "$OUT/rt$hz" --force 2>"$OUT/rt$hz.err" || { log "plant failed: $(tail -n1 "$OUT/rt$hz.err")"; kill $F 2>/dev/null; }
  wait $F 2>/dev/null
  kill -INT $CBL1 $CBL2 2>/dev/null; wait $CBL1 $CBL2 2>/dev/null
  stop_candump
done

"$PY" - "$OUT" >>"$B" <<'PY'
import re, statistics, sys
out = sys.argv[1]
def frames(path):
    for l in open(path):
        m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-Fa-f]+)#([0-9A-Fa-f]*)", l)
        if m:
            yield float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))
def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))]
# Lockstep: Sync (0x020, tick in bytes 2-3) to the DipoleCommand (0x010) of the same tick.
sync, cmd, syncs = {}, {}, []
for t, i, d in frames(f"{out}/lockstep.candump.log"):
    if i == 0x020:
        tick = d[2] | d[3] << 8
        sync.setdefault(tick, t)
        syncs.append(t)
    elif i == 0x010 and len(d) >= 4:
        cmd.setdefault(d[2] | d[3] << 8, t)
rtt = [(cmd[k] - sync[k]) * 1e6 for k in sync if k in cmd and cmd[k] >= sync[k]]
per = [(b - a) * 1e6 for a, b in zip(syncs, syncs[1:])]
if rtt:
    print(f"BENCH vcan.step_rtt_us {pct(rtt, .5):.1f}")
    print(f"BENCH vcan.step_rtt_p99_us {pct(rtt, .99):.1f}")
    print(f"BENCH vcan.step_period_us {pct(per, .5):.1f}")
    print(f"BENCH vcan.step_period_p99_us {pct(per, .99):.1f}")
for hz in (10, 100):
    ts = [t for t, i, _ in frames(f"{out}/rt{hz}.candump.log") if i == 0x020]
    dev = [abs((b - a) - 1 / hz) * 1e6 for a, b in zip(ts, ts[1:])]
    if dev:
        print(f"BENCH vcan.jitter{hz}.median_us {pct(dev, .5):.1f}")
        print(f"BENCH vcan.jitter{hz}.p99_us {pct(dev, .99):.1f}")
        print(f"BENCH vcan.jitter{hz}.max_us {max(dev):.1f}")
        print(f"BENCH vcan.jitter{hz}.periods {len(dev)}")
    # The plant's last line: "plant: S steps, C commands on time, L late, M missed, ...".
    try:
        m = re.search(r"(\d+) steps, (\d+) commands on time, (\d+) late, (\d+) missed",
                      open(f"{out}/rt{hz}.err").read().splitlines()[-1])
        if m:
            print(f"BENCH vcan.rt{hz}.steps {m.group(1)}")
            print(f"BENCH vcan.rt{hz}.on_time {m.group(2)}")
            print(f"BENCH vcan.rt{hz}.missed {m.group(4)}")
    except (OSError, IndexError):
        pass
    # canbusload prints one line per second: "vcan0@125000 <frames> <bits> <payload bits> <n>%".
    # The first and last seconds are partial (start-up, shut-down): use the median second.
    for kind, suffix in (("worst", ""), ("exact", "-exact")):
        rows = []
        try:
            for l in open(f"{out}/rt{hz}.canbusload{suffix}"):
                m = re.match(r"\s*\S+@\d+\s+(\d+)\s+(\d+)\s+(\d+)\s+(\d+)%", l)
                if m and int(m.group(1)) > 0:
                    rows.append((int(m.group(1)), int(m.group(2))))
        except OSError:
            pass
        if len(rows) >= 3:
            rows = sorted(rows[1:-1])
            fr, bits = rows[len(rows) // 2]
            print(f"BENCH vcan.canbusload{hz}.{kind}.frames_per_s {fr}")
            print(f"BENCH vcan.canbusload{hz}.{kind}.bits_per_s {bits}")
            print(f"BENCH vcan.canbusload{hz}.{kind}.bits_per_frame {bits / fr:.2f}")
PY
cat "$B"
log "results in $B"
