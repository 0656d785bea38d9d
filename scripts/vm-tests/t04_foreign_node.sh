# A foreign node on vcan0 during an MPC run: malformed frames (bad CRC, short, 29-bit, remote),
# unknown ids and a flood of random frames, among them random 8-byte payloads on the dipole id
# 0x010. Neither process may panic or stall; both count the rejections; the run completes.
# Then a real-time plant alone under the same random 0x010 flood: about 1 frame in 8000 passes
# the CRC and the counter window, and none may be applied (truth.csv = the clean run's).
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
# Random 8-byte payloads on 0x010: random CRC byte, counter, flags, tick echo and dipole. The
# few that pass the checker echo a foreign tick and must not be applied.
timeout 60 cangen vcan0 -g 0 -n 20000 -I 010 -L 8 -D r -p 10 2>>"$T/cangen.err"; c3=$?
log "cangen flood of 2 x 10000 + 20000 (0x010) frames: exit $c1 $c2 $c3; plant still running: $(kill -0 $ppid 2>/dev/null && echo yes || echo no)"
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
  # A random 0x010 frame that passes the checker (its tick is foreign: counted, not applied)
  # also becomes the counter reference, so the flight node's next command may be rejected as
  # out of sequence: one more missed step per such frame, at most.
  foreign=$(report "$T/run/plant_report.json" commands_foreign_tick)
  [ -n "$foreign" ] || { echo "  no commands_foreign_tick in plant_report.json"; ok=0; foreign=0; }
  [ "$missed" -le $((5 + foreign)) ] || { echo "  $missed commands missed under the flood (more than 5 + $foreign)"; ok=0; }
  # Lockstep applies one command per step, of that step's tick: every answered step is on time.
  ontime=$(report "$T/run/plant_report.json" commands_on_time)
  [ $((ontime + missed)) = "$want" ] || { echo "  $ontime on time + $missed missed != $want steps"; ok=0; }
  log "plant: $foreign commands with a foreign tick (not applied), $ontime on time"
  [ "$rej" -ge "$sent" ] 2>/dev/null || { echo "  plant rejected $rej frames, fewer than the $sent malformed ones"; ok=0; }
  log "plant: $rej frames rejected, $(report "$T/run/plant_report.json" commands_missed) commands missed, $(report "$T/run/plant_report.json" commands_late) late"
else
  echo "  no plant_report.json"; ok=0
fi
frej=$(grep -o '[0-9]* rejected' "$T/run/flight.err" | tail -n1 | cut -d' ' -f1)
[ "${frej:-0}" -gt 0 ] || { echo "  flight reports no rejected frames"; ok=0; }
log "flight: ${frej:-?} frames rejected"

# Real time, plant alone (no flight node, so nothing should ever be applied), 0.5 min at 10x:
# clean, then under a random 0x010 flood (bursts over the whole run). The
# truth log only depends on the commands applied: it must be the clean run's bit for bit.
for v in clean flood; do
  # stderr beside the folder, not in it: the plant refuses a non-empty --out it did not write.
  "$BIN/plant" --bus vcan0 --realtime --speed 10 --minutes 0.5 --out "$T/rt-$v" 2>"$T/rt-$v.plant.err" &
  rpid=$!
  wait_socket $rpid || fail "real-time plant did not start"
  g4=
  if [ $v = flood ]; then
    # Bursts of 2000 as fast as the socket takes them, until the plant is done.
    ( while kill -0 $rpid 2>/dev/null; do
        timeout 60 cangen vcan0 -g 0 -n 2000 -I 010 -L 8 -D r -p 10 2>>"$T/cangen.err"; sleep 0.05
      done ) &
    g4=$!
  fi
  wait_for $rpid 60; rrc=$?
  [ -n "$g4" ] && { kill $g4 2>/dev/null; wait $g4 2>/dev/null; }
  log "real-time plant ($v) exit $rrc: $(cat "$T/rt-$v/plant_report.json" 2>/dev/null)"
  [ $rrc = 0 ] || { echo "  real-time plant ($v) exit $rrc"; ok=0; }
done
r="$T/rt-flood/plant_report.json"
if [ -f "$r" ]; then
  rrej=$(report "$r" commands_rejected)
  [ "${rrej:-0}" -ge 1000 ] || { echo "  real-time flood: only ${rrej:-?} DipoleCommands rejected"; ok=0; }
  [ "$(report "$r" commands_on_time)" = 0 ] && [ "$(report "$r" commands_late)" = 0 ] \
    || { echo "  real-time flood: a random command counted on time or late"; ok=0; }
  log "real-time flood: $rrej commands rejected by the checker, $(report "$r" commands_foreign_tick) passed it with a foreign tick (not applied)"
fi
cmp -s "$T/rt-clean/truth.csv" "$T/rt-flood/truth.csv" \
  || { echo "  real-time flood: truth.csv differs from the clean run's (a random command was applied)"; ok=0; }
[ $ok = 1 ]
