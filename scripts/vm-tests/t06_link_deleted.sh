# The interface is deleted during a run (as when a USB adapter is unplugged): both processes
# must stop with a clear error naming it (no panic, no hang). Uses vcan1, recreated afterwards.
source "$ROOT/scripts/vm-tests/lib.sh"
d="$T/run"; mkdir -p "$d"
start_flight "$d/flight.err" --bus vcan1 --controller bdot --reproducible
fpid=$FLIGHT_PID
"$BIN/plant" --bus vcan1 --minutes 10 --out "$d" --shared-out --force 2>"$d/plant.err" &
ppid=$!
wait_socket $ppid || fail "plant did not start"
sleep 1.5
alive=no; kill -0 $ppid 2>/dev/null && alive=yes
ip link del dev vcan1; log "vcan1 deleted (plant running: $alive)"
wait_for $ppid 30; prc=$?
wait_for $fpid 30; frc=$?
ip link add dev vcan1 type vcan && ip link set up vcan1
log "plant exit $prc: $(tail -n2 "$d/plant.err" | tr '\n' ' ')"
log "flight exit $frc: $(tail -n2 "$d/flight.err" | tr '\n' ' ')"
ok=1
[ $alive = yes ] || { echo "  the run ended before the interface was deleted"; ok=0; }
grep -qi panick "$d/plant.err" "$d/flight.err" && { echo "  panic"; ok=0; }
for p in plant:$prc flight:$frc; do
  n=${p%%:*} rc=${p#*:}
  [ "$rc" = 124 ] && { echo "  $n did not stop (hangs on a deleted interface)"; ok=0; continue; }
  [ "$rc" != 0 ] || { echo "  $n exited 0 although its interface was deleted"; ok=0; }
  grep -q "vcan1" "$d/$n.err" || { echo "  $n's error does not name vcan1"; ok=0; }
done
[ $ok = 1 ]
