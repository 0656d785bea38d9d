# Helpers shared by the VM tests (sourced). Expects ROOT, BIN, T (this test's folder), PY.
log() { echo "  [$(date +%H:%M:%S)] $*" >&2; }
fail() { echo "  FAIL: $*" >&2; exit 1; }

# Starts the flight binary in the background and waits until its CAN socket is bound (it
# creates its --ready-file then), so the plant's first sync is not sent before anyone listens.
# Sets FLIGHT_PID.
start_flight() {
  local errlog="$1"; shift
  local ready="$errlog.ready" i
  rm -f "$ready"
  "$BIN/flight" --ready-file "$ready" "$@" 2>"$errlog" &
  FLIGHT_PID=$!
  for i in $(seq 1 300); do
    [ -e "$ready" ] && { rm -f "$ready"; return 0; }
    kill -0 "$FLIGHT_PID" 2>/dev/null || fail "flight exited before its bus was open (see $errlog)"
    sleep 0.05
  done
  fail "flight did not open its bus within 15 s (see $errlog)"
}

# Waits (up to 10 s) until process $1 has a socket open.
wait_socket() {
  local pid=$1 i
  for i in $(seq 1 200); do
    kill -0 "$pid" 2>/dev/null || return 1
    if ls -l "/proc/$pid/fd" 2>/dev/null | grep -q 'socket:'; then sleep 0.1; return 0; fi
    sleep 0.05
  done
  return 1
}

# Waits for pid $1 at most $2 seconds; returns its exit code, or 124 (and kills it) on timeout.
wait_for() {
  local pid=$1 secs=$2 i
  for i in $(seq 1 $((secs * 10))); do
    kill -0 "$pid" 2>/dev/null || { wait "$pid"; return $?; }
    sleep 0.1
  done
  kill "$pid" 2>/dev/null; sleep 0.5; kill -9 "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  return 124
}

# candump in log format (-L) of everything on $1 into $2; sets CANDUMP_PID. Stop with
# stop_candump, which moves the log to $2. candump writes to tmpfs with an 8 MB receive buffer:
# on the VM's shared folder (9p, synchronous writes) it falls behind and the kernel drops
# frames (measured: 4077 of 9361 frames kept).
start_candump() {
  CANDUMP_DEST="$2"
  CANDUMP_TMP="$(mktemp "${TMPDIR_FAST:-/dev/shm}/candump.XXXXXX")"
  candump -L -r 8388608 "$1" > "$CANDUMP_TMP" &
  CANDUMP_PID=$!
  wait_socket "$CANDUMP_PID" || fail "candump did not start"
}
stop_candump() {
  sleep 0.3
  kill -INT "$CANDUMP_PID" 2>/dev/null; wait "$CANDUMP_PID" 2>/dev/null || true
  mv "$CANDUMP_TMP" "$CANDUMP_DEST"
}

# A value of plant_report.json.
# (No python here: it takes seconds to start inside the emulated VM.)
report() { grep -o "\"$2\":[^,}]*" "$1" | head -n1 | cut -d: -f2; }

# A lockstep run of plant + flight as two processes on $1 into folder $2, controller $3,
# minutes $4; extra arguments go to the plant. stderr of each into $2/{plant,flight}.err
# (the plant shares the folder: --shared-out; --force replaces its files of an earlier call);
# exit codes in PLANT_RC and FLIGHT_RC.
two_process_run() {
  local ifc=$1 out=$2 ctl=$3 min=$4; shift 4
  mkdir -p "$out"
  start_flight "$out/flight.err" --bus "$ifc" --controller "$ctl" --reproducible \
    --status-log "$out/flight_status.csv"
  local fpid=$FLIGHT_PID
  timeout -k 5 240 "$BIN/plant" --bus "$ifc" --minutes "$min" --out "$out" --shared-out --force "$@" 2>"$out/plant.err"
  PLANT_RC=$?
  wait_for "$fpid" 20; FLIGHT_RC=$?
}
