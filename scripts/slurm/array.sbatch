#!/usr/bin/env bash
# One task of an ensemble's job array (scripts/slurm/submit): shard SLURM_ARRAY_TASK_ID of the
# folder's task count. Its exit status is hil's: 1 when a member failed (its line in the shard
# file says why, and the merge job names it).
#SBATCH --job-name=hil-ensemble
set -euo pipefail
dir=${1:?usage: array.sbatch ENSEMBLE-DIR}
hil=$(cat "$dir/hil.path")
n=$(cat "$dir/tasks")
i=${SLURM_ARRAY_TASK_ID:?not a job array task}
mapfile -t args < "$dir/ensemble.args"
echo "task $i/$n on $(hostname) at $(date -u +%FT%TZ): hil ensemble ${args[*]} --shard $i/$n"
# --force: a requeued task writes its shard again.
"$hil" ensemble "${args[@]}" --shard "$i/$n" --jobs "${SLURM_CPUS_PER_TASK:-1}" \
  --out "$dir/shards/shard-$i.jsonl" --force > "$dir/shards/shard-$i.stats.json"
