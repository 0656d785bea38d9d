# candump -l of the MPC run on vcan0 (recorded by t01_lockstep), decoded with cantools and the
# DBC: every frame decodes, gyro = truth within one LSB at each truth row's time.
source "$ROOT/scripts/vm-tests/lib.sh"
R="$VM_OUT/t01_lockstep"
if [ ! -s "$R/mpc-vcan.candump.log" ]; then
  log "no recording from t01_lockstep: recording an MPC run now"
  R="$T"
  start_candump vcan0 "$R/mpc-vcan.candump.log"
  two_process_run vcan0 "$R/mpc-vcan" mpc "${VM_TEST_MINUTES:-3}"
  stop_candump
  [ "$PLANT_RC" = 0 ] || fail "plant failed: $(tail -n2 "$R/mpc-vcan/plant.err")"
fi
n_dump=$(wc -l <"$R/mpc-vcan.candump.log") n_plant=$(wc -l <"$R/mpc-vcan/bus.log")
log "candump log: $n_dump frames; the plant's bus.log (all it sent and received): $n_plant"
# The plant hears every frame the flight node sends: with no third node, both logs hold the same frames.
[ "$n_dump" = "$n_plant" ] || { echo "  candump has $n_dump frames, the plant logged $n_plant: frames were lost"; bad=1; }
"$PY" "$ROOT/scripts/vm-tests/decode_check.py" "$ROOT/protocol/qli_adcs.dbc" \
  "$R/mpc-vcan.candump.log" "$R/mpc-vcan/truth.csv" || bad=1
# Same frames in the same order as the plant's own log (time stamps aside).
if cmp -s <(cut -d' ' -f3 "$R/mpc-vcan.candump.log") <(cut -d' ' -f3 "$R/mpc-vcan/bus.log"); then
  log "candump frames == the plant's bus.log frames, in order"
else
  log "candump frames in another order than the plant's bus.log (the plant logs a received frame when it reads it; not an error): $(cmp <(cut -d' ' -f3 "$R/mpc-vcan.candump.log") <(cut -d' ' -f3 "$R/mpc-vcan/bus.log") 2>&1 | head -n1)"
fi
[ -z "${bad:-}" ]
