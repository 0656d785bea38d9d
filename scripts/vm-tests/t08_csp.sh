# Plant and flight as two processes talking CSP (CFP v1 and v2, 29-bit ids) on vcan0, MPC,
# 2 simulated minutes: truth.csv and bus.log equal the in-process native run's byte for byte
# (the nodes see the same native frames above the CSP adapter); the wire, recorded by candump,
# carries only 29-bit frames; `hil csp-decode` of that recording gives exactly the frames the
# plant logged (the same packets, as a multiset of id#data).
source "$ROOT/scripts/vm-tests/lib.sh"
MIN=${VM_TEST_MINUTES:-2}
ok=1
"$BIN/hil" run --controller mpc --minutes "$MIN" --out "$T/native" --force --no-plots -q \
  || fail "hil run (virtual, native) failed"
for tr in csp1 csp2; do
  log "$tr: hil run --bus vcan0 --transport $tr (candump recording)"
  start_candump vcan0 "$T/$tr.candump.log"
  timeout -k 5 240 "$BIN/hil" run --bus vcan0 --transport "$tr" --controller mpc --minutes "$MIN" \
    --out "$T/$tr" --force --no-plots 2>"$T/$tr.err"
  rc=$?
  stop_candump
  [ $rc = 0 ] || { echo "  $tr: hil run --bus vcan0 failed ($rc): $(tail -n3 "$T/$tr.err")"; ok=0; continue; }
  for f in truth.csv bus.log; do
    if cmp -s "$T/native/$f" "$T/$tr/$f"; then
      log "$tr: $f == in-process native run ($(wc -l <"$T/$tr/$f") lines)"
    else
      echo "  $tr: $f differs from the native run: $(cmp "$T/native/$f" "$T/$tr/$f" 2>&1 | head -n1)"; ok=0
    fi
  done
  wire=$(wc -l <"$T/$tr.candump.log")
  std=$(awk '{ split($3, a, "#"); if (length(a[1]) != 8) n++ } END { print n + 0 }' "$T/$tr.candump.log")
  log "$tr: candump saw $wire frames, $std with an 11-bit id"
  [ "$wire" -gt 0 ] && [ "$std" = 0 ] || { echo "  $tr: the wire must carry only 29-bit CFP frames ($std of $wire are not)"; ok=0; }
  "$BIN/hil" csp-decode --transport "$tr" "$T/$tr.candump.log" >"$T/$tr.decoded.log" 2>"$T/$tr.decode.err" \
    || { echo "  $tr: csp-decode failed: $(cat "$T/$tr.decode.err")"; ok=0; continue; }
  log "$tr: $(cat "$T/$tr.decode.err")"
  if cmp -s <(cut -d' ' -f3 "$T/$tr.decoded.log" | sort) <(cut -d' ' -f3 "$T/$tr/bus.log" | sort); then
    log "$tr: decoded wire == the plant's bus.log ($(wc -l <"$T/$tr.decoded.log") frames)"
  else
    echo "  $tr: the decoded wire differs from the plant's bus.log:"
    diff <(cut -d' ' -f3 "$T/$tr.decoded.log" | sort) <(cut -d' ' -f3 "$T/$tr/bus.log" | sort) | head -n 6
    ok=0
  fi
done
[ $ok = 1 ]
