# vcan0 goes down for a while and comes back during a run (lockstep, then real time): both
# processes log it, keep going, and finish; the plant counts the missed commands. The outage is
# measured (the `ip` calls themselves take up to a second in a slow emulated VM), and the run
# must go on for a while after it: the flight must see the plant's steps again.
source "$ROOT/scripts/vm-tests/lib.sh"
ok=1
run_with_outage() {
  local name=$1 minutes=$2 before=$3 down=$4; shift 4
  local d="$T/$name"
  mkdir -p "$d"
  local ctl=$1; shift
  start_flight "$d/flight.err" --bus vcan0 --controller $ctl --reproducible --status-log "$d/flight_status.csv"
  local fpid=$FLIGHT_PID
  # The plant's board-silence limit (5 s by default) would rightly end the run as "board
  # lost" once the outage plus a command timeout (2 s) passes it: here the board is known to
  # come back, so the limit is 30 s.
  "$BIN/plant" --bus vcan0 --minutes "$minutes" --out "$d" --shared-out --force --board-silence-s 30 "$@" 2>"$d/plant.err" &
  local ppid=$!
  wait_socket $ppid || fail "plant did not start"
  sleep "$before"
  local alive=no; kill -0 $ppid 2>/dev/null && alive=yes
  ip link set vcan0 down || fail "ip link set vcan0 down failed"
  local t_down=$EPOCHREALTIME
  log "$name: vcan0 down (plant running: $alive)"
  sleep "$down"
  ip link set vcan0 up || fail "ip link set vcan0 up failed"
  local t_up=$EPOCHREALTIME up_alive=no
  kill -0 $ppid 2>/dev/null && up_alive=yes
  log "$name: vcan0 up after $(awk -v a="$t_down" -v b="$t_up" 'BEGIN { printf "%.1f", b - a }') s (plant running: $up_alive)"
  wait_for $ppid 300; local prc=$?
  wait_for "$fpid" 20; local frc=$?
  log "$name: plant exit $prc: $(tail -n1 "$d/plant.err")"
  log "$name: flight exit $frc: $(tail -n1 "$d/flight.err")"
  log "$name: plant_report.json: $(cat "$d/plant_report.json" 2>/dev/null)"
  log "$name: plant said: $(grep -v '^plant: [0-9]* steps' "$d/plant.err" | sort | uniq -c | sort -rn | head -n4 | tr -s ' ' | tr '\n' ';')"
  log "$name: flight said: $(grep -v '^flight: [0-9]* steps' "$d/flight.err" | sort | uniq -c | sort -rn | head -n4 | tr -s ' ' | tr '\n' ';')"
  [ $alive = yes ] || { echo "  $name: the run ended before the outage (make it longer)"; ok=0; }
  [ $up_alive = yes ] || { echo "  $name: the run ended during the outage (make it longer)"; ok=0; }
  grep -qi panick "$d/plant.err" "$d/flight.err" && { echo "  $name: panic"; ok=0; }
  [ $prc = 0 ] || { echo "  $name: plant exit $prc"; ok=0; }
  [ $frc = 0 ] || { echo "  $name: flight exit $frc (124 = did not end)"; ok=0; }
  grep -q "is down" "$d/plant.err" || { echo "  $name: the plant did not report the interface down"; ok=0; }
  local want; want=$(awk -v m="$minutes" 'BEGIN { printf "%d", m * 600 + 0.5 }')
  [ -f "$d/plant_report.json" ] && [ "$(report "$d/plant_report.json" steps)" = "$want" ] \
    || { echo "  $name: the plant did not run all $want steps"; ok=0; }
  [ -f "$d/plant_report.json" ] && [ "$(report "$d/plant_report.json" commands_missed)" -ge 1 ] \
    || { echo "  $name: no missed command counted during the outage"; ok=0; }
}
# Lockstep, MPC: 6 simulated minutes take ~20-30 s in the VM; down for 3 s after 1.5 s.
run_with_outage lockstep "${VM_TEST_LOCKSTEP_MINUTES:-6}" 1.5 3 mpc
# Real time at 10x (10 ms period), B-dot (the MPC's ~15 ms per step in the emulated VM would
# not keep up): 2 simulated minutes = 12 s; down for 2 s after 2 s, so that the link is up
# again for several seconds even when the VM is slow.
run_with_outage realtime 2 2 2 bdot --realtime --speed 10
[ $ok = 1 ]
