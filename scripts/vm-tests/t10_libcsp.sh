# A stock libcsp (../shared/tools/libcsp: commit 19b7394f, CSP_PORT_MAX_BIND 16, promiscuous
# filter off) closes the loop with the bench over CSP 2 on vcan0:
# 1. libcsp's csp_can_node sends PROTOCOL.md's worked examples of the default port plan
#    (CSP 1 and 2): candump records exactly the table's frames.
# 2. The C B-dot OBC of docs/examples/libcsp_obc (built on the host, static, by
#    scripts/vm-tests/run) is the flight computer of `hil run --flight external --transport
#    csp2`: every step's command arrives on time and is applied, the plant rejects none of its
#    frames, and truth.csv equals the in-process `hil run --controller bdot` byte for byte (the
#    same law in f64, the same operations: the same commands).
# 3. The same with a Python B-dot answering through `csp_can_node relay` (relay_bdot.py).
# 4. CSP 1: 30 steps of 0.1 s command timeouts; the board waits on (it gets no Sync), so it is
# still running when the plant ends (wait_for then stops it: 124), and the plant heard nothing.
"$OBC" -d vcan0 -a 1 -p 2 -v 1 -w 600 -q >"$T/obc_csp1.err" 2>&1 &
opid=$!
wait_text $opid "$T/obc_csp1.err" listening || fail "bdot_obc -v 1 did not start: $(cat "$T/obc_csp1.err")"
plant_against obc_csp1 "$T/obc_csp1.err" $opid csp1 --minutes 0.05 --command-timeout-ms 100
r="$T/obc_csp1/plant_report.json"
on_time=$(report "$r" commands_on_time); missed=$(report "$r" commands_missed); heard=$(report "$r" frames_received)
if [ "$BOARD_RC" = 124 ] && [ "$on_time" = 0 ] && [ "$missed" = 30 ] && [ "$heard" = 0 ]; then
  log "obc_csp1: as libcsp#708 says: the libcsp node never answered (no Sync reassembled), the plant received nothing (30 of 30 steps missed)"
else
  echo "  obc_csp1: expected libcsp#708's loss (board still waiting, 0 frames to the plant, 30 missed): board exit $BOARD_RC, frames received $heard, on time $on_time, missed $missed; $(tail -n2 "$T/obc_csp1.err")"
  ok=0
fi
[ $ok = 1 ]
