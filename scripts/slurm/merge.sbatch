#!/usr/bin/env bash
# The merge job of an ensemble (scripts/slurm/submit), after the whole array (afterany):
# stats.json, the detumble-time CDF, and `status` naming the failed and missing members.
# Exit status 1 when the ensemble is incomplete.
#SBATCH --job-name=hil-merge
set -uo pipefail
dir=${1:?usage: merge.sbatch ENSEMBLE-DIR}
hil=$(cat "$dir/hil.path")
shopt -s nullglob
shards=()
for f in "$dir"/shards/shard-*.jsonl; do
  if [ -f "$f" ]; then shards+=("$f"); else echo "merge: $f is not a file: left out"; fi
done
if [ ${#shards[@]} = 0 ]; then
  echo "incomplete: no shard file at all (every task failed before writing; see $dir/logs)" | tee "$dir/status"
  exit 1
fi
"$hil" merge "${shards[@]}" > "$dir/stats.json" 2> "$dir/merge.err"
rc=$?
cat "$dir/merge.err"
"$hil" ensemble-plot "${shards[@]}" --out "$dir" --force || echo "merge: the CDF figure was not drawn"
if [ $rc = 0 ]; then
  echo complete > "$dir/status"
else
  { printf 'incomplete: '; sed 's/^hil: error: //' "$dir/merge.err"; } > "$dir/status"
fi
cat "$dir/status"
exit $rc
