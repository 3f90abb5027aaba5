#!/bin/bash
# Submits a sharded emslev sweep as a Slurm job array and its merge as a job that runs once
# every shard succeeded (afterok). Usage:
#   examples/slurm/submit.sh TASKS OUTDIR SCENARIO --grid KEY=A:B:N [--grid ...] [--set K=V ...]
# (the sweep's arguments as separate words: `--grid KEY=A:B:N`, not `--grid=…`)
# Prints the array's and the merge's job ids. The merged CSV is OUTDIR/sweep.csv.
set -euo pipefail
if [ $# -lt 4 ]; then
    sed -n '2,6p' "$0" >&2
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
    --output="$out/emslev-sweep-%A_%a.log" --export=ALL "$here/sweep-array.sbatch")
# The merge needs only the grid (the --grid words of the sweep), not the --set overrides.
merge_grid=$(printf '%s\n' "$@" | awk 'p{print "--grid " $0; p=0} /^--grid$/{p=1}' | tr '\n' ' ')
shards=$(for ((i = 0; i < tasks; i++)); do printf '%s ' "$out/shard-$i.csv"; done)
merge=$(sbatch --parsable --dependency="afterok:$array" --chdir="$PWD" \
    --output="$out/emslev-merge-%j.log" \
    --wrap="'$emslev' study merge --out '$out/sweep.csv' $merge_grid $shards")
echo "array $array merge $merge"
