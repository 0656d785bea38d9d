# A missing interface: both binaries exit non-zero with a message naming it, no panic.
source "$ROOT/scripts/vm-tests/lib.sh"
ok=1
for b in flight plant; do
  out="$T/$b.err"
  args=(--bus nosuch0); [ $b = plant ] && args+=(--minutes 0.1 --out "$T/plant-out")
  timeout 20 "$BIN/$b" "${args[@]}" 2>"$out"; rc=$?
  log "$b --bus nosuch0: exit $rc: $(head -c 300 "$out")"
  [ $rc -ne 0 ] && [ $rc -ne 124 ] || { echo "  $b: exit code $rc, expected a failure"; ok=0; }
  grep -q nosuch0 "$out" || { echo "  $b: the message does not name nosuch0"; ok=0; }
  grep -qi panick "$out" && { echo "  $b: panicked"; ok=0; }
done
# An interface that exists but is down.
ip link add dev vcandown type vcan 2>/dev/null
timeout 20 "$BIN/flight" --bus vcandown 2>"$T/down.err" & pid=$!
sleep 2
if kill -0 $pid 2>/dev/null; then
  kill -INT $pid; wait $pid; rc=$?
  log "flight --bus vcandown (down): still waiting after 2 s (ok: it opens a down interface and waits); exit $rc after SIGINT: $(tr '\n' ' ' <"$T/down.err" | head -c 300)"
else
  wait $pid; rc=$?
  log "flight --bus vcandown (down): exit $rc: $(head -c 300 "$T/down.err")"
  grep -qi panick "$T/down.err" && { echo "  flight on a down interface panicked"; ok=0; }
fi
ip link del dev vcandown 2>/dev/null
[ $ok = 1 ]
