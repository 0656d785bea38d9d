# The plant-side frames (0x020 sync, 0x030 gyro, 0x031 mag) of the recorded MPC run replayed
# with canplayer into a fresh `flight` on vcan1: it answers with the same dipole commands.
source "$ROOT/scripts/vm-tests/lib.sh"
R="$VM_OUT/t01_lockstep/mpc-vcan.candump.log"
[ -s "$R" ] || R="$VM_OUT/t02_candump_decode/mpc-vcan.candump.log"
[ -s "$R" ] || fail "no recorded run (run t01_lockstep first)"
grep -E '^\([0-9.]+\) vcan0 0(20|30|31)#' "$R" > "$T/sensors.log"
log "replaying $(wc -l <"$T/sensors.log") plant frames of $R on vcan1"
start_candump vcan1 "$T/replay.candump.log"
start_flight "$T/flight.err" --bus vcan1 --controller mpc --reproducible --status-log "$T/flight_status.csv"
fpid=$FLIGHT_PID
s=$EPOCHREALTIME
timeout 240 canplayer -I "$T/sensors.log" vcan1=vcan0 || fail "canplayer failed"
wait_for "$fpid" 20; frc=$?
stop_candump
log "replay took $(awk -v a="$s" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }') s; flight exit $frc: $(tail -n1 "$T/flight.err")"
[ $frc = 0 ] || fail "flight did not finish cleanly on the replay (exit $frc)"
"$PY" "$ROOT/scripts/vm-tests/compare_dipoles.py" "$R" "$T/replay.candump.log" || exit 1
f="$VM_OUT/t01_lockstep/mpc-vcan/flight_status.csv"
if [ -f "$f" ]; then
  # Everything but the compute time (measured, so it differs from run to run).
  cmp -s <(sed "s/,[^,]*$//" "$f") <(sed "s/,[^,]*$//" "$T/flight_status.csv") \
    && log "flight_status.csv of the replay == the recorded run's (all but compute_time_us)" \
    || fail "flight_status.csv of the replay differs from the recorded run's (compute time aside)"
fi
