# plant and flight as two processes on vcan0 (lockstep), B-dot and MPC, 3 simulated minutes:
# truth.csv must equal the in-process run's byte for byte. Also `hil run --bus vcan0`.
source "$ROOT/scripts/vm-tests/lib.sh"
MIN=${VM_TEST_MINUTES:-3}
ok=1
for ctl in bdot mpc; do
  log "$ctl: in-process (virtual bus)"
  "$BIN/hil" run --controller $ctl --minutes "$MIN" --out "$T/$ctl-virtual" --force --no-plots -q --flight-bus-log \
    || { echo "  $ctl: hil run (virtual) failed"; ok=0; continue; }
  log "$ctl: plant + flight processes on vcan0 (candump recording)"
  start_candump vcan0 "$T/$ctl-vcan.candump.log"
  s=$EPOCHREALTIME
  two_process_run vcan0 "$T/$ctl-vcan" $ctl "$MIN"
  wall=$(awk -v a="$s" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.2f", b - a }')
  stop_candump
  log "$ctl: plant exit $PLANT_RC, flight exit $FLIGHT_RC, ${wall} s wall; $(tail -n1 "$T/$ctl-vcan/plant.err")"
  log "$ctl: $(tail -n1 "$T/$ctl-vcan/flight.err")"
  log "$ctl: plant_report.json $(cat "$T/$ctl-vcan/plant_report.json" 2>/dev/null)"
  [ "$PLANT_RC" = 0 ] && [ "$FLIGHT_RC" = 0 ] || { echo "  $ctl: a process failed"; ok=0; }
  log "$ctl: hil run --bus vcan0"
  timeout -k 5 240 "$BIN/hil" run --bus vcan0 --controller $ctl --minutes "$MIN" \
    --out "$T/$ctl-hil-vcan" --force --no-plots --flight-bus-log 2>"$T/$ctl-hil-vcan.err" \
    || { echo "  $ctl: hil run --bus vcan0 failed: $(tail -n3 "$T/$ctl-hil-vcan.err")"; ok=0; }
  for v in vcan hil-vcan; do
    a="$T/$ctl-virtual/truth.csv" b="$T/$ctl-$v/truth.csv"
    if cmp -s "$a" "$b"; then
      log "$ctl: truth.csv of $v == virtual ($(wc -l <"$a") lines, $(md5sum <"$a" | cut -c1-12))"
    else
      echo "  $ctl: truth.csv of $v differs from the in-process run: $(cmp "$a" "$b" 2>&1 | head -n1)"
      diff <(head -n 400 "$a") <(head -n 400 "$b") | head -n 6
      ok=0
    fi
    # The plant's bus log (every frame it sent and received, stamped with simulated time) and
    # the flight log without its compute-time column must be the same too.
    if cmp -s "$T/$ctl-virtual/bus.log" "$T/$ctl-$v/bus.log"; then
      log "$ctl: bus.log of $v == virtual ($(wc -l <"$T/$ctl-$v/bus.log") frames)"
    else
      echo "  $ctl: bus.log of $v differs from virtual: $(cmp "$T/$ctl-virtual/bus.log" "$T/$ctl-$v/bus.log" 2>&1 | head -n1)"; ok=0
    fi
    if cmp -s <(sed "s/,[^,]*$//" "$T/$ctl-virtual/flight_status.csv") <(sed "s/,[^,]*$//" "$T/$ctl-$v/flight_status.csv"); then
      log "$ctl: flight_status.csv of $v == virtual (all but compute_time_us)"
    else
      echo "  $ctl: flight_status.csv of $v differs from virtual (compute time aside)"; ok=0
    fi
  done
  # The flight process's own bus log (flight --bus-log, stamped with the Sync's simulated
  # time): the same frames as in-process. Required: the same lines; reported: the same order.
  a="$T/$ctl-virtual/flight_bus.log" b="$T/$ctl-hil-vcan/flight_bus.log"
  if [ -s "$a" ] && cmp -s <(sort "$a") <(sort "$b"); then
    cmp -s "$a" "$b" && same="in the same order" || same="in another order"
    log "$ctl: flight_bus.log of hil-vcan == virtual ($(wc -l <"$a") frames, $same)"
  else
    echo "  $ctl: flight_bus.log of hil-vcan differs from virtual: $(diff <(sort "$a") <(sort "$b") 2>&1 | head -n 4)"; ok=0
  fi
  for v in vcan hil-vcan; do
    r="$T/$ctl-$v/plant_report.json"
    log "$ctl: $v: commands on time $(report "$r" commands_on_time), late $(report "$r" commands_late), missed $(report "$r" commands_missed), frames rejected $(report "$r" frames_rejected), wall $(report "$r" wall_time_s) s"
  done
done
[ $ok = 1 ]
