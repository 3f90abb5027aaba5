#!/bin/bash
# One shard of an emslev sweep per Slurm array task. Submit with examples/slurm/submit.sh (which
# also queues the merge), or by hand:
#   export EMSLEV=$(command -v emslev) SCENARIO=scenarios/ch6-pd.toml OUT=sweep \
#     ARGS="--grid controller.kp=17000:24000:40 --grid controller.kd=20000:60000:40"
#   sbatch --array=0-15 --export=ALL examples/slurm/sweep-array.sbatch
# Every task writes $OUT/shard-<task>.csv; a task that is requeued or re-run resumes its file
# (points already in it are skipped). `emslev study merge` then checks that no point is missing
# or doubled.
#SBATCH --job-name=emslev-sweep
#SBATCH --output=emslev-sweep-%A_%a.log
set -euo pipefail
: "${SCENARIO:?set SCENARIO to the scenario file}"
: "${ARGS:?set ARGS to the sweep arguments (--grid KEY=A:B:N ..., --set K=V ...)}"
: "${OUT:?set OUT to the output directory}"
EMSLEV=${EMSLEV:-emslev}
task=${SLURM_ARRAY_TASK_ID:?not an array task (submit with --array=0-N)}
count=${SLURM_ARRAY_TASK_COUNT:?}
first=${SLURM_ARRAY_TASK_MIN:-0}
mkdir -p "$OUT"
# ARGS holds several words on purpose (--grid KEY=A:B:N ...); values have no spaces.
# shellcheck disable=SC2086
exec "$EMSLEV" study sweep "$SCENARIO" $ARGS \
    --csv "$OUT/shard-$task.csv" --shard "$((task - first))/$count"
