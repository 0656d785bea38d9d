# A stock libcsp (../shared/tools/libcsp: commit 19b7394f, CSP_PORT_MAX_BIND 16, promiscuous
# filter off) closes the loop with the bench over CSP 2 on vcan0:
# 1. libcsp's csp_can_node sends PROTOCOL.md's worked examples of the default port plan
#    (CSP 1 and 2): candump records exactly the table's frames.
# 2. The C B-dot OBC of docs/examples/libcsp_obc (built on the host, static, by
#    scripts/vm-tests/run) is the flight computer of `hil run --flight external --transport
#    csp2`: every step's command arrives on time and is applied, the plant rejects none of its
#    frames, and truth.csv equals the in-process `hil run --controller bdot` byte for byte (the
#    same law in f64, the same operations: the same commands).
# 3. The same with a Python B-dot answering through `csp_can_node relay` (relay_bdot.py).
# 4. CSP 1: libcsp at this commit drops every multi-frame CFP 1 packet it receives (libcsp#708)
#    and every message is two frames, so the OBC never answers and the plant gets no command;
#    measured here, so that a fixed libcsp shows up as this test failing.
source "$ROOT/scripts/vm-tests/lib.sh"
MIN=${VM_TEST_MINUTES:-1}
OBC="${VM_LIBCSP_OBC:-$BIN/bdot_obc}"
LIBCSP="${VM_LIBCSP:-$ROOT/../shared/tools/libcsp}"
NODE="$LIBCSP/node/csp_can_node"
[ -x "$OBC" ] || fail "$OBC missing: scripts/vm-tests/run builds it (make -C docs/examples/libcsp_obc LIBCSP=...)"
[ -x "$NODE" ] || fail "$NODE missing (libcsp's node, under the checkout's ../shared/tools/libcsp; VM_LIBCSP overrides)"
ok=1
steps_want=$(awk -v m="$MIN" 'BEGIN { printf "%d", m * 600 + 0.5 }')

# 1. The worked examples, from PROTOCOL.md's default-plan table, sent by libcsp.
md="$ROOT/protocol/PROTOCOL.md"
rows=$(grep -A4 '^| message (default plan)' "$md" | grep -E '^\| [A-Za-z]+, (plant|flight) [0-9]+ -> ')
[ "$(printf '%s\n' "$rows" | wc -l)" = 3 ] || fail "PROTOCOL.md: the default plan's worked examples (3 rows) not found"
while IFS='|' read -r _ what v1 v2 _; do
  set -- $(echo "$what" | sed -E 's/.* ([0-9]+) -> [a-z]+ ([0-9]+), prio ([0-9]), port ([0-9]+).*/\1 \2 \3 \4/')
  src=$1 dst=$2 prio=$3 port=$4
  for v in 1 2; do
    want=$(if [ $v = 1 ]; then echo "$v1"; else echo "$v2"; fi | tr -d '` ')
    start_candump vcan0 "$T/example.candump"
    "$NODE" -d vcan0 -a "$src" -v $v -p "$prio" -s "$port" -x send "$dst" "$port" 1122334455667788 >"$T/example.out" 2>&1
    stop_candump
    got=$(awk '{ print $3 }' "$T/example.candump" | paste -sd, -)
    if [ "$got" = "$want" ]; then log "libcsp CSP $v, ${what# }: $got (= PROTOCOL.md)"
    else echo "  libcsp CSP $v, $what: sent $got, PROTOCOL.md says $want ($(cat "$T/example.out"))"; ok=0; fi
  done
done <<<"$rows"

"$BIN/hil" run --controller bdot --minutes "$MIN" --out "$T/native" --force --no-plots -q \
  || fail "hil run --controller bdot (virtual, native) failed"

# Waits up to 20 s for file $2 to contain $3 while pid $1 lives.
wait_text() {
  local i
  for i in $(seq 1 400); do
    grep -q "$3" "$2" 2>/dev/null && return 0
    kill -0 "$1" 2>/dev/null || return 1
    sleep 0.05
  done
  return 1
}

# A lockstep run of the plant alone (`hil run --flight external`) against the board already
# started as pid $3 (its stderr $2); name $1, transport $4, extra hil arguments after.
# Sets HIL_RC and BOARD_RC.
plant_against() {
  local name=$1 err=$2 pid=$3 tr=$4; shift 4
  timeout -k 5 300 "$BIN/hil" run --flight external --bus vcan0 --transport "$tr" --controller bdot \
    --out "$T/$name" --force --no-plots -q "$@" 2>"$T/$name.hil.err"
  HIL_RC=$?
  wait_for "$pid" 20; BOARD_RC=$?
  log "$name: hil exit $HIL_RC, board exit $BOARD_RC: $(tail -n1 "$err")"
}

# Every step's command on time and applied, nothing of the board's rejected, truth = native.
check_closed_loop() {
  local name=$1 r="$T/$1/plant_report.json" k v
  [ "$HIL_RC" = 0 ] && [ "$BOARD_RC" = 0 ] || { echo "  $name: hil exit $HIL_RC, board exit $BOARD_RC: $(tail -n3 "$T/$name.hil.err")"; ok=0; return; }
  [ -f "$r" ] || { echo "  $name: no plant_report.json"; ok=0; return; }
  log "$name: $(cat "$r")"
  for k in steps commands_on_time; do
    v=$(report "$r" $k)
    [ "$v" = "$steps_want" ] || { echo "  $name: $k = $v, expected $steps_want"; ok=0; }
  done
  for k in commands_late commands_missed commands_foreign_tick actuator_timeout_steps frames_rejected; do
    v=$(report "$r" $k)
    [ "$v" = 0 ] || { echo "  $name: $k = $v, expected 0"; ok=0; }
  done
  if cmp -s "$T/native/truth.csv" "$T/$name/truth.csv"; then
    log "$name: truth.csv == the in-process native B-dot run ($(wc -l <"$T/$name/truth.csv") lines)"
  else
    echo "  $name: truth.csv differs from the native B-dot run: $(cmp "$T/native/truth.csv" "$T/$name/truth.csv" 2>&1 | head -n1)"; ok=0
  fi
}

# 2. The C OBC on libcsp, CSP 2. -w 600: a slow VM (debug binaries, no KVM) took over 60 s to
# start the plant once, and the board gave up waiting for its first Sync.
"$OBC" -d vcan0 -a 1 -p 2 -v 2 -w 600 -q >"$T/obc_csp2.err" 2>&1 &
opid=$!
wait_text $opid "$T/obc_csp2.err" listening || fail "bdot_obc did not start: $(cat "$T/obc_csp2.err")"
plant_against obc_csp2 "$T/obc_csp2.err" $opid csp2 --minutes "$MIN"
check_closed_loop obc_csp2

# 3. A Python B-dot through csp_can_node relay, CSP 2.
rm -f "$T/relay.ready"
"$PY" "$ROOT/scripts/vm-tests/relay_bdot.py" "$T/relay.ready" "$NODE" -d vcan0 -a 1 -v 2 2>"$T/relay_csp2.err" &
rpid=$!
for i in $(seq 1 600); do [ -e "$T/relay.ready" ] && break; kill -0 $rpid 2>/dev/null || break; sleep 0.05; done
[ -e "$T/relay.ready" ] || fail "relay_bdot.py did not start: $(cat "$T/relay_csp2.err")"
plant_against relay_csp2 "$T/relay_csp2.err" $rpid csp2 --minutes "$MIN"
check_closed_loop relay_csp2

# 4. CSP 1: 30 steps of 0.1 s command timeouts; the board waits on (it gets no Sync), so it is
# still running when the plant ends (wait_for then stops it: 124), and the plant heard nothing.
"$OBC" -d vcan0 -a 1 -p 2 -v 1 -w 600 -q >"$T/obc_csp1.err" 2>&1 &
opid=$!
wait_text $opid "$T/obc_csp1.err" listening || fail "bdot_obc -v 1 did not start: $(cat "$T/obc_csp1.err")"
plant_against obc_csp1 "$T/obc_csp1.err" $opid csp1 --minutes 0.05 --command-timeout-ms 100
r="$T/obc_csp1/plant_report.json"
on_time=$(report "$r" commands_on_time); missed=$(report "$r" commands_missed); heard=$(report "$r" frames_received)
if [ "$BOARD_RC" = 124 ] && [ "$on_time" = 0 ] && [ "$missed" = 30 ] && [ "$heard" = 0 ]; then
  log "obc_csp1: as libcsp#708 says: the libcsp node never answered (no Sync reassembled), the plant received nothing (30 of 30 steps missed)"
else
  echo "  obc_csp1: expected libcsp#708's loss (board still waiting, 0 frames to the plant, 30 missed): board exit $BOARD_RC, frames received $heard, on time $on_time, missed $missed; $(tail -n2 "$T/obc_csp1.err")"
  ok=0
fi
[ $ok = 1 ]
