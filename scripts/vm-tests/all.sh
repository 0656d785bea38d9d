#!/usr/bin/env bash
# The SocketCAN tests, all from one boot: run inside the VM by scripts/vm-tests/run (or
# scripts/vm-run scripts/vm-tests/all.sh), or directly on a Linux machine with vcan0/vcan1 up.
#
#   bash scripts/vm-tests/all.sh [TEST...]      (TEST: a file name under scripts/vm-tests/t*)
#
# Needs: release binaries plant, flight, hil in $HIL_BIN (default $CARGO_TARGET_DIR/release or
# target/release), can-utils, python3 with cantools ($VM_PYTHON). Results under $VM_OUT.
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
HERE="$ROOT/scripts/vm-tests"
export ROOT
export BIN="${HIL_BIN:-${CARGO_TARGET_DIR:-$ROOT/target}/release}"
export PY="${VM_PYTHON:-python3}"
export VM_OUT="${VM_OUT:-$(mktemp -d /tmp/vm-tests.XXXXXX)}"
t_start=$EPOCHREALTIME

echo "vm-tests: binaries from $BIN, results in $VM_OUT"
for b in plant flight hil; do
  [ -x "$BIN/$b" ] || { echo "vm-tests: $BIN/$b missing: build first (cargo build --release -p plant -p flight -p hil)"; exit 2; }
done
for t in candump cansend cangen canplayer ip; do
  command -v "$t" >/dev/null || { echo "vm-tests: $t missing (apt-get install can-utils iproute2)"; exit 2; }
done
"$PY" -c 'import importlib.util as u, sys; sys.exit(u.find_spec("cantools") is None)' || { echo "vm-tests: $PY has no cantools (pip install -r scripts/requirements.txt)"; exit 2; }
for i in vcan0 vcan1; do
  ip link show "$i" >/dev/null 2>&1 || { echo "vm-tests: $i missing (scripts/vcan-setup vcan0 vcan1)"; exit 2; }
  ip link set up "$i"
done

elapsed() { awk -v a="$1" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }'; }

if [ $# -gt 0 ]; then tests=("$@"); else tests=($(cd "$HERE" && ls t[0-9]*.sh)); fi
passed=0 failed=0 failed_names=()
for t in "${tests[@]}"; do
  t="$(basename "$t" .sh)"
  export T="$VM_OUT/$t"
  mkdir -p "$T"
  echo "=== $t"
  s=$EPOCHREALTIME
  bash "$HERE/$t.sh" > >(tee "$T/test.log") 2>&1
  rc=$?
  ip link set up vcan0; ip link set up vcan1   # in case a test left them down
  d=$(elapsed "$s")
  if [ $rc = 0 ]; then passed=$((passed + 1)); echo "--- $t: ok (${d} s)"
  else failed=$((failed + 1)); failed_names+=("$t"); echo "--- $t: FAILED (exit $rc, ${d} s)"; fi
done
total=$(elapsed "$t_start")
echo
[ $failed -gt 0 ] && echo "failed: ${failed_names[*]}"
echo "$passed passed, $failed failed (${total} s)"
[ $failed = 0 ]
