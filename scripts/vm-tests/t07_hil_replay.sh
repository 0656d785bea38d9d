# Over real SocketCAN, `hil replay` plays the plant-side frames of the recorded MPC run
# (the plant's own bus.log from t01) in lockstep onto vcan1, where a `flight` process answers;
# the comparison report must pass (every dipole command equal to the recorded one).
source "$ROOT/scripts/vm-tests/lib.sh"
R="$VM_OUT/t01_lockstep/mpc-vcan/bus.log"
[ -s "$R" ] || fail "no recorded run (run t01_lockstep first): $R"
start_flight "$T/flight.err" --bus vcan1 --controller mpc --reproducible
fpid=$FLIGHT_PID
s=$EPOCHREALTIME
timeout 300 "$BIN/hil" replay "$R" --bus vcan1 --timing lockstep --timeout-ms 2000 --json "$T/replay.json" > "$T/replay.txt" 2> "$T/replay.err"
rc=$?
wait_for "$fpid" 20; frc=$?
log "replay took $(awk -v a="$s" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }') s, exit $rc; flight exit $frc"
cat "$T/replay.txt" >&2
[ $rc = 0 ] || { tail -n 20 "$T/replay.err" >&2; fail "hil replay over vcan1 did not pass (exit $rc)"; }
grep -q '"pass": *true' "$T/replay.json" || fail "replay.json does not say pass"
[ $frc = 0 ] || fail "flight did not finish cleanly (exit $frc)"
