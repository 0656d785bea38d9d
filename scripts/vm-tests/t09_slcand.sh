# The flight firmware (QEMU mps2-an386) on real SocketCAN: its UART made the SocketCAN interface
# slcan0 by the kernel's slcan driver (`slcand -o -c -s8 TTY slcan0`), joined to vcan0 both ways
# by can-gw (`cangw`), and the plant in real time on vcan0 for VM_SLCAND_MINUTES (default 0.5)
# simulated minutes, once per controller of VM_SLCAND_CONTROLLERS (default "bdot mpc").
# Asserts, from plant_report.json, truth.csv and candump recordings of vcan0 and slcan0: the
# firmware's DipoleCommand (0x010), FlightStatus (0x100), FlightHeartbeat (0x701) and, with
# MPC, MpcStatus (0x101) are on vcan0; the plant applied a command of the firmware's (on time,
# or late: echoing the previous tick) in >= VM_SLCAND_MIN_APPLIED_PCT (90) % of the steps, and
# on time in >= VM_SLCAND_MIN_ON_TIME_PCT (50) % (measured in a VM under load: B-dot 97 %,
# MPC 96 %; the serial line's TCP ends run without Nagle: see scripts/vm-tests/run); no frame
# rejected (CRC, sequence,
# ...); the controller acts (commanded and applied dipoles not all zero); nothing but the
# protocol's ids on either interface (the firmware's `X` timing lines must stay on the serial
# line: the slcan driver drops them).
#
# The serial line: in the VM (VM_GUEST=1) the firmware's QEMU runs on the host, served by
# scripts/vm-tests/run (QEMU inside the emulated VM is too slow: see there), on the guest's
# VM_SLCAND_TTY (/dev/ttyS1); run directly on a machine with vcan, `hil mcu-serve --serial pty`
# here. Without the can-gw module the plant runs on slcan0 itself (said in the log). Skipped,
# loudly, only with VM_SLCAND=0 (e.g. a kernel without the slcan module).
source "$ROOT/scripts/vm-tests/lib.sh"
if [ "${VM_SLCAND:-1}" = 0 ]; then
  echo "  SKIPPED: VM_SLCAND=0: the firmware on slcand is not tested"
  exit 0
fi
MIN=${VM_SLCAND_MINUTES:-0.5}
CONTROLLERS=${VM_SLCAND_CONTROLLERS:-bdot mpc}
MIN_APPLIED=${VM_SLCAND_MIN_APPLIED_PCT:-90}
MIN_ON_TIME=${VM_SLCAND_MIN_ON_TIME_PCT:-50}
for t in slcand cangw stty; do
  command -v "$t" >/dev/null || fail "$t missing (apt-get install can-utils coreutils; scripts/setup)"
done
modprobe slcan 2>/dev/null || fail "no slcan kernel module (this kernel: $(uname -r)); set VM_SLCAND=0 to skip this test"
if modprobe can-gw 2>/dev/null; then GW=1 IFC=vcan0; else
  GW=0 IFC=slcan0
  log "no can-gw kernel module: the plant runs on slcan0 itself (no cangw to vcan0)"
fi

# One run with controller $1 into $T/$1; sets ok=0 on a failed check.
one_run() {
  local ctl=$1 D="$T/$1"
  mkdir -p "$D"
  # --- the firmware's serial line
  SERVE_PID="" HOST_SERVED="" SLCAND_PID=""
  if [ "${VM_GUEST:-0}" = 1 ]; then
    [ -n "${VM_SLCAND_TTY:-}" ] || fail "in the VM the firmware's QEMU runs on the host: run this test through scripts/vm-tests/run (it serves the firmware on the guest's /dev/ttyS1)"
    TTY=$VM_SLCAND_TTY
    # The host removes the stop file once the last run's firmware has ended.
    for i in $(seq 1 50); do [ -e "$VM_OUT/.slcand-stop" ] || break; sleep 0.2; done
    [ -e "$VM_OUT/.slcand-stop" ] && fail "the host did not end the last run's firmware"
    echo "$ctl" > "$VM_OUT/.slcand-request.tmp" && mv "$VM_OUT/.slcand-request.tmp" "$VM_OUT/.slcand-request"
    HOST_SERVED=1
    log "$ctl: firmware: QEMU on the host (scripts/vm-tests/run), its UART0 on the guest's $TTY"
  else
    rm -f "$D/fw.pty"
    "$BIN/hil" mcu-serve --no-build --controller "$ctl" --serial pty --pty-file "$D/fw.pty" \
      >"$D/mcu-serve.out" 2>"$D/mcu-serve.err" &
    SERVE_PID=$!
    for i in $(seq 1 100); do [ -s "$D/fw.pty" ] && break; sleep 0.1; done
    [ -s "$D/fw.pty" ] || fail "hil mcu-serve made no pty: $(cat "$D/mcu-serve.err")"
    TTY=$(cat "$D/fw.pty")
    log "$ctl: firmware: hil mcu-serve --controller $ctl --serial pty: $TTY"
  fi
  stty -F "$TTY" raw -echo 115200 || fail "stty $TTY failed"
  # The firmware answers slcan's version query: proof that the line is up (the host's QEMU
  # connects within a second of the request).
  cat "$TTY" > "$D/probe.out" &
  local probe=$! up=0
  for i in $(seq 1 60); do
    printf 'V\r' > "$TTY"
    sleep 0.5
    grep -q V0100 "$D/probe.out" && { up=1; break; }
  done
  kill $probe 2>/dev/null; wait $probe 2>/dev/null
  [ $up = 1 ] || fail "the firmware did not answer V on $TTY within 30 s ($(cat "$VM_OUT/.slcand-host.err" "$D/mcu-serve.err" 2>/dev/null | tail -n3))"
  log "$ctl: firmware answers on $TTY (V0100)"

  # --- slcan0, joined to vcan0
  slcand -o -c -s8 -S 115200 -F "$TTY" slcan0 2>"$D/slcand.err" &
  SLCAND_PID=$!
  for i in $(seq 1 50); do ip link show slcan0 >/dev/null 2>&1 && break; sleep 0.1; done
  ip link set up slcan0 || fail "slcand made no slcan0: $(cat "$D/slcand.err")"
  if [ "$GW" = 1 ]; then
    cangw -A -s slcan0 -d vcan0 -e && cangw -A -s vcan0 -d slcan0 -e || fail "cangw -A failed"
    log "$ctl: slcan0 up, cangw slcan0 <-> vcan0"
  fi
  start_candump vcan0 "$D/vcan0.candump.log"
  local vpid=$CANDUMP_PID vtmp=$CANDUMP_TMP
  start_candump slcan0 "$D/slcan0.candump.log"

  # --- the plant in real time
  local s=$EPOCHREALTIME rc wall
  timeout -k 5 200 "$BIN/plant" --bus "$IFC" --realtime --minutes "$MIN" --out "$D/plant" --force 2>"$D/plant.err"
  rc=$?
  wall=$(awk -v a="$s" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')
  stop_candump
  kill -INT "$vpid" 2>/dev/null; wait "$vpid" 2>/dev/null; mv "$vtmp" "$D/vcan0.candump.log"
  [ "$GW" = 1 ] && log "$ctl: cangw: $(cangw -L 2>&1 | tr '\n' ';')"
  cleanup
  log "$ctl: plant on $IFC: exit $rc, ${wall} s wall; $(tail -n1 "$D/plant.err")"
  [ $rc = 0 ] || { echo "  FAIL: $ctl: the plant failed ($rc): $(tail -n3 "$D/plant.err")"; ok=0; return; }
  local R="$D/plant/plant_report.json"
  log "$ctl: plant_report.json: $(cat "$R")"

  # --- the checks
  local steps on_time late foreign rejected crc seq cmd_rej applied_pct on_time_pct
  steps=$(report "$R" steps) on_time=$(report "$R" commands_on_time) late=$(report "$R" commands_late)
  foreign=$(report "$R" commands_foreign_tick) rejected=$(report "$R" frames_rejected)
  crc=$(report "$R" crc_error) seq=$(report "$R" wrong_sequence) cmd_rej=$(report "$R" commands_rejected)
  applied_pct=$(awk -v a="$on_time" -v b="$late" -v n="$steps" 'BEGIN { printf "%.1f", n ? 100 * (a + b) / n : 0 }')
  on_time_pct=$(awk -v a="$on_time" -v n="$steps" 'BEGIN { printf "%.1f", n ? 100 * a / n : 0 }')
  check "$ctl: status complete" '[ "$(report "$R" status)" = "\"complete\"" ]'
  check "$ctl: commands applied in $applied_pct % of $steps steps ($on_time on time, $late late, $foreign of a foreign tick) >= $MIN_APPLIED %" \
    'awk -v p="$applied_pct" -v m="$MIN_APPLIED" "BEGIN { exit !(p >= m) }"'
  check "$ctl: commands on time in $on_time_pct % of the steps >= $MIN_ON_TIME %" \
    'awk -v p="$on_time_pct" -v m="$MIN_ON_TIME" "BEGIN { exit !(p >= m) }"'
  check "$ctl: no frame rejected by the plant ($rejected; CRC $crc, sequence $seq, commands $cmd_rej)" \
    '[ "$rejected" = 0 ] && [ "$crc" = 0 ] && [ "$seq" = 0 ] && [ "$cmd_rej" = 0 ]'
  local ifc d unknown
  for ifc in vcan0 slcan0; do
    d="$D/$ifc.candump.log"
    log "$ctl: $ifc: frames by id: $(ids "$d")"
    unknown=$(awk '{ split($3, a, "#"); if (a[1] !~ /^(010|020|030|031|100|101|700|701)$/) n++ } END { print n + 0 }' "$d")
    check "$ctl: $ifc: only the protocol's ids, $unknown others (no X line made a frame)" '[ "$unknown" = 0 ]'
  done
  local L="$D/vcan0.candump.log" n010 n100 n101 n701 nonzero mx_max
  [ "$GW" = 1 ] || L="$D/slcan0.candump.log"
  n010=$(count "$L" 010) n100=$(count "$L" 100) n101=$(count "$L" 101) n701=$(count "$L" 701)
  check "$ctl: the firmware's frames on $IFC: DipoleCommand $n010, FlightStatus $n100 (>= 90 % of $steps steps), FlightHeartbeat $n701 (>= 1)" \
    '[ $((n010 * 10)) -ge $((steps * 9)) ] && [ $((n100 * 10)) -ge $((steps * 9)) ] && [ "$n701" -ge 1 ]'
  if [ "$ctl" = mpc ]; then
    check "$ctl: MpcStatus $n101 (>= 90 % of the steps)" '[ $((n101 * 10)) -ge $((steps * 9)) ]'
  fi
  # DipoleCommand: CRC, counter, tick (2 bytes), m_x (i32 LE, 1e-6 A m^2): hex digits 9-16.
  nonzero=$(awk '{ split($3, a, "#"); if (a[1] == "010" && substr(a[2], 9, 8) != "00000000") n++ } END { print n + 0 }' "$L")
  mx_max=$(awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "mx_am2") c = i; next }
    { v = $c < 0 ? -$c : $c; if (v > m) m = v } END { print m + 0 }' "$D/plant/truth.csv")
  check "$ctl: the controller acts: $nonzero of $n010 DipoleCommands non-zero, largest |m_x| applied (truth.csv) $mx_max A m^2" \
    '[ "$nonzero" -gt 0 ] && awk -v m="$mx_max" "BEGIN { exit !(m > 0) }"'
}

cleanup() {
  [ -n "${SLCAND_PID:-}" ] && { kill "$SLCAND_PID" 2>/dev/null; wait "$SLCAND_PID" 2>/dev/null; }
  SLCAND_PID=""
  [ "$GW" = 1 ] && cangw -F 2>/dev/null
  [ -n "${SERVE_PID:-}" ] && { kill "$SERVE_PID" 2>/dev/null; wait "$SERVE_PID" 2>/dev/null; }
  SERVE_PID=""
  [ -n "${HOST_SERVED:-}" ] && : > "$VM_OUT/.slcand-stop"
  HOST_SERVED=""
  # slcand gone: its interface goes with it.
  for i in $(seq 1 50); do ip link show slcan0 >/dev/null 2>&1 || break; sleep 0.1; done
  return 0
}
trap cleanup EXIT
ok=1
check() { if eval "$2"; then log "ok: $1"; else echo "  FAIL: $1"; ok=0; fi; }
ids() { awk '{ split($3, a, "#"); n[a[1]]++ } END { for (i in n) printf "%s:%d ", i, n[i] }' "$1"; }
count() { awk -v id="$2" '{ split($3, a, "#"); if (a[1] == id) n++ } END { print n + 0 }' "$1"; }
for ctl in $CONTROLLERS; do
  case "$ctl" in bdot|mpc) one_run "$ctl" ;; *) fail "VM_SLCAND_CONTROLLERS: '$ctl' is not bdot or mpc" ;; esac
done
[ $ok = 1 ]
