# Option parsing shared by the experiments and scripts/{reproduce,bench,mcu-loop}, so they all
# take the same style: `--runs N`, `--out DIR`, `--minutes M`, `-h`/`--help` printing the
# script's header comment, and an unknown option (or a positional argument) is an error that
# prints the usage lines. Sourced, before the script changes directory:
#
#   . "$(dirname "$0")/experiments/options.sh"     # or "$(dirname "$0")/options.sh"
#   while [ $# -gt 0 ]; do
#     case "$1" in
#       --runs) opt_count "$@"; RUNS=$2; shift 2 ;;
#       -h|--help) opt_help ;;
#       *) opt_unknown "$1" ;;
#     esac
#   done

# The script's own path, absolute: it still names the file after the script's `cd`.
OPT_SELF="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
OPT_NAME="$(basename "$0")"

# The header comment: from line 2 to the first line that is not a comment (so the help is
# always the whole header, whatever its length).
opt_header() { awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "$OPT_SELF"; }

# -h/--help: the header on stdout, exit 0.
opt_help() { opt_header; exit 0; }

# The synopsis lines of the header (those that start with the script's path).
opt_usage() { opt_header | grep -E '^ +scripts/' >&2 || true; }

# An error about the command line: the message, the usage, exit 2.
opt_fail() {
  echo "$OPT_NAME: $*" >&2
  echo "usage:" >&2
  opt_usage
  echo "($OPT_NAME --help says more)" >&2
  exit 2
}

# An unknown option or a positional argument.
opt_unknown() {
  case "$1" in
    -*) opt_fail "unknown option $1" ;;
    *) opt_fail "unexpected argument $1 (options only, e.g. --out DIR)" ;;
  esac
}

# OPTION VALUE...: the option must have a value (not another option).
opt_value() {
  if [ $# -lt 2 ] || [ -z "$2" ] || [[ "$2" == --* ]]; then opt_fail "$1 needs a value"; fi
}

# OPTION VALUE...: a whole number > 0 (members, jobs).
opt_count() {
  opt_value "$@"
  [[ "$2" =~ ^[0-9]+$ ]] && [ "$((10#$2))" -gt 0 ] || opt_fail "$1 needs a whole number > 0, got '$2'"
}

# OPTION VALUE...: a number > 0 (minutes; decimals allowed).
opt_number() {
  opt_value "$@"
  [[ "$2" =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)$ ]] && [[ ! "$2" =~ ^[0.]+$ ]] ||
    opt_fail "$1 needs a number > 0, got '$2'"
}

# DIR: a new folder of this call's own inside DIR (DIR made if missing), its path on stdout.
# A script writes only there, so nothing already in DIR (an earlier call's results, a user's
# files) is replaced, and it never needs hil's --force.
opt_run_dir() {
  mkdir -p "$1" || opt_fail "cannot create $1"
  mktemp -d "$1/run-XXXX" || opt_fail "cannot create a folder in $1"
}
