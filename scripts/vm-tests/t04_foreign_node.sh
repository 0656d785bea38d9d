# A foreign node on vcan0 during an MPC run: malformed frames (bad CRC, short, 29-bit, remote),
# unknown ids and a flood of random frames. Neither process may panic or stall; both count the
# rejections; the run completes.
source "$ROOT/scripts/vm-tests/lib.sh"
MIN=${VM_TEST_MINUTES:-3}
mkdir -p "$T/run"
start_flight "$T/run/flight.err" --bus vcan0 --controller mpc --reproducible --status-log "$T/run/flight_status.csv"
fpid=$FLIGHT_PID
"$BIN/plant" --bus vcan0 --minutes "$MIN" --out "$T/run" --shared-out --force 2>"$T/run/plant.err" &
ppid=$!
wait_socket $ppid || fail "plant did not start"
sent=0
send() { cansend vcan0 "$1" && sent=$((sent + 1)); }
for i in 1 2 3 4 5; do
  send 030#0011223344556677        # gyro id, bad CRC
  send 020#FF00000000000000        # sync id, bad CRC
  send 010#FF00000000000000        # dipole id, bad CRC: the plant's input
  send 123#0102030405060708        # unknown id
  send 7FF#DEADBEEFDEADBEEF        # unknown id
  send 020#0102                    # wrong length
  send 010#                        # empty frame
  send 12345678#0011223344556677   # 29-bit id
  send 010#R                       # remote frame
  send 020#R8                      # remote frame with DLC 8
done
log "cansend: $sent malformed/unknown frames"
# Flood: random 11-bit ids (so also the protocol's) with 7 data bytes (wrong length), and random
# 29-bit ids with 8: all malformed or unknown, whatever the random data.
timeout 60 cangen vcan0 -g 0 -n 10000 -I r -L 7 -D r -p 10 2>"$T/cangen.err"; c1=$?
timeout 60 cangen vcan0 -g 0 -n 10000 -e -I r -L 8 -D r -p 10 2>>"$T/cangen.err"; c2=$?
log "cangen flood of 2 x 10000 frames: exit $c1 $c2; plant still running: $(kill -0 $ppid 2>/dev/null && echo yes || echo no)"
# Then, for the rest of the run, bad-CRC frames on the ids both nodes act on (sync, dipole),
# every 2 ms. (Random data here would pass the CRC once in 256 frames: see docs/OBC_GUIDE.md.)
timeout 60 cangen vcan0 -g 2 -n 1500 -I 20 -L 8 -D 0001000000000000 2>>"$T/cangen.err" &
g2=$!
timeout 60 cangen vcan0 -g 2 -n 1500 -I 10 -L 8 -D 0001000000000000 2>>"$T/cangen.err" &
g3=$!
wait_for $ppid 150; prc=$?
kill $g2 $g3 2>/dev/null; wait $g2 $g3 2>/dev/null
wait_for "$fpid" 20; frc=$?
log "plant exit $prc: $(tail -n1 "$T/run/plant.err")"
log "flight exit $frc: $(tail -n1 "$T/run/flight.err")"
log "plant_report.json: $(cat "$T/run/plant_report.json" 2>/dev/null)"
ok=1
grep -qi panick "$T/run/plant.err" "$T/run/flight.err" && { echo "  a process panicked"; ok=0; }
[ $prc = 0 ] || { echo "  plant exit $prc"; ok=0; }
[ $frc = 0 ] || { echo "  flight exit $frc (124 = stalled)"; ok=0; }
fsteps=$(grep -o '^flight: [0-9]* steps' "$T/run/flight.err" | tail -n1 | cut -d' ' -f2)
if [ -f "$T/run/plant_report.json" ]; then
  steps=$(report "$T/run/plant_report.json" steps)
  rej=$(report "$T/run/plant_report.json" frames_rejected)
  want=$(awk -v m="$MIN" 'BEGIN { printf "%d", m * 600 + 0.5 }')
  [ "$steps" = "$want" ] || { echo "  plant ran $steps steps, expected $want"; ok=0; }
  # A flood can overflow a socket's receive queue, so the kernel may drop a frame: a Sync (the
  # flight node cannot answer that step) or a DipoleCommand (the plant never sees the answer).
  # Either way the plant counts the step missed. Allowed while rare and accounted for.
  missed=$(report "$T/run/plant_report.json" commands_missed)
  [ "${fsteps:-0}" -le "$want" ] && [ $(( ${fsteps:-0} + missed )) -ge "$want" ] \
    || { echo "  flight answered ${fsteps:-?} steps, plant missed $missed, of $want"; ok=0; }
  [ "$missed" -le 5 ] || { echo "  $missed commands missed under the flood (more than 5)"; ok=0; }
  [ "$rej" -ge "$sent" ] 2>/dev/null || { echo "  plant rejected $rej frames, fewer than the $sent malformed ones"; ok=0; }
  log "plant: $rej frames rejected, $(report "$T/run/plant_report.json" commands_missed) commands missed, $(report "$T/run/plant_report.json" commands_late) late"
else
  echo "  no plant_report.json"; ok=0
fi
frej=$(grep -o '[0-9]* rejected' "$T/run/flight.err" | tail -n1 | cut -d' ' -f1)
[ "${frej:-0}" -gt 0 ] || { echo "  flight reports no rejected frames"; ok=0; }
log "flight: ${frej:-?} frames rejected"
[ $ok = 1 ]
