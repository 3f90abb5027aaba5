#!/bin/bash
# Submits `emslev tune --speeds` as a Slurm job array, one shard of the optimiser's starts per
# task, and its merge as a job that runs once every shard succeeded (afterok). Usage:
#   examples/slurm/submit-tune.sh TASKS OUTDIR SCENARIO --speeds ... --starts N [tune options]
# (the options as separate words, values without spaces; TASKS at most N)
# Prints the array's and the merge's job ids. The merge replays every shard's journal into
# OUTDIR/tune.jsonl (no run again), picks the best over all starts, and writes
# OUTDIR/tuned.toml and OUTDIR/tune.json.
set -euo pipefail
if [ $# -lt 4 ]; then
    sed -n '2,8p' "$0" >&2
    exit 2
fi
tasks=$1 out=$2 scenario=$3
shift 3
here=$(cd "$(dirname "$0")" && pwd)
emslev=${EMSLEV:-$(command -v emslev)}
mkdir -p "$out"
EMSLEV=$emslev SCENARIO=$scenario OUT=$out ARGS="$*"
export EMSLEV SCENARIO OUT ARGS
array=$(sbatch --parsable --array="0-$((tasks - 1))" --chdir="$PWD" \
    --output="$out/emslev-tune-%A_%a.log" --export=ALL "$here/tune-array.sbatch")
from=$(for ((i = 0; i < tasks; i++)); do printf -- '--journal-from %s ' "$out/tune-$i.jsonl"; done)
merge=$(sbatch --parsable --dependency="afterok:$array" --chdir="$PWD" \
    --output="$out/emslev-tune-merge-%j.log" \
    --wrap="'$emslev' tune '$scenario' $* --journal '$out/tune.jsonl' $from --write-scenario '$out/tuned.toml' --json > '$out/tune.json'")
echo "array $array merge $merge"
