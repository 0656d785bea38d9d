# vcan0 goes down for a while and comes back during a run (lockstep, then real time): both
# processes log it, keep going, and finish; the plant counts the missed commands.
source "$ROOT/scripts/vm-tests/lib.sh"
ok=1
run_with_outage() {
  local name=$1 minutes=$2 before=$3 down=$4; shift 4
  local d="$T/$name"
  mkdir -p "$d"
  local ctl=$1; shift
  start_flight "$d/flight.err" --bus vcan0 --controller $ctl --reproducible --status-log "$d/flight_status.csv"
  local fpid=$FLIGHT_PID
  "$BIN/plant" --bus vcan0 --minutes "$minutes" --out "$d" --shared-out --force "$@" 2>"$d/plant.err" &
  local ppid=$!
  wait_socket $ppid || fail "plant did not start"
  sleep "$before"
  local alive=no; kill -0 $ppid 2>/dev/null && alive=yes
  ip link set vcan0 down; log "$name: vcan0 down (plant running: $alive)"
  sleep "$down"
  ip link set vcan0 up; log "$name: vcan0 up after ${down} s"
  wait_for $ppid 300; local prc=$?
  wait_for "$fpid" 20; local frc=$?
  log "$name: plant exit $prc: $(tail -n1 "$d/plant.err")"
  log "$name: flight exit $frc: $(tail -n1 "$d/flight.err")"
  log "$name: plant_report.json: $(cat "$d/plant_report.json" 2>/dev/null)"
  log "$name: plant said: $(grep -v '^plant: [0-9]* steps' "$d/plant.err" | sort | uniq -c | sort -rn | head -n4 | tr -s ' ' | tr '\n' ';')"
  log "$name: flight said: $(grep -v '^flight: [0-9]* steps' "$d/flight.err" | sort | uniq -c | sort -rn | head -n4 | tr -s ' ' | tr '\n' ';')"
  [ $alive = yes ] || { echo "  $name: the run ended before the outage (make it longer)"; ok=0; }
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
# Lockstep, MPC: 6 simulated minutes take ~20 s in the VM; down for 3 s after 1.5 s.
run_with_outage lockstep "${VM_TEST_LOCKSTEP_MINUTES:-6}" 1.5 3 mpc
# Real time at 10x (10 ms period), B-dot (the MPC's ~15 ms per step in the emulated VM would
# not keep up): 1 simulated minute = 6 s; down for 2 s after 2 s.
run_with_outage realtime 1 2 2 bdot --realtime --speed 10
[ $ok = 1 ]
