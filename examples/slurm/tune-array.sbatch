#!/bin/bash
# One shard of an `emslev tune --speeds` per Slurm array task: the optimiser starts k with
# k mod N = task, into $OUT/tune-<task>.jsonl. Submit with examples/slurm/submit-tune.sh (which
# also queues the merge), or by hand:
#   export EMSLEV=$(command -v emslev) SCENARIO=scenarios/cruise-700.toml OUT=tune \
#     ARGS="--speeds 600,700 --seeds 1,2,3 --param controller.kp=600:4000 --starts 8"
#   sbatch --array=0-7 --export=ALL examples/slurm/tune-array.sbatch
# A task that is requeued or re-run resumes its journal (its evaluations are replayed).
#SBATCH --job-name=emslev-tune
#SBATCH --output=emslev-tune-%A_%a.log
set -euo pipefail
: "${SCENARIO:?set SCENARIO to the scenario file}"
: "${ARGS:?set ARGS to the tune arguments (--speeds ..., --param ..., --starts N ...)}"
: "${OUT:?set OUT to the output directory}"
EMSLEV=${EMSLEV:-emslev}
task=${SLURM_ARRAY_TASK_ID:?not an array task (submit with --array=0-N)}
count=${SLURM_ARRAY_TASK_COUNT:?}
first=${SLURM_ARRAY_TASK_MIN:-0}
mkdir -p "$OUT"
# ARGS holds several words on purpose; values have no spaces.
# shellcheck disable=SC2086
exec "$EMSLEV" tune "$SCENARIO" $ARGS \
    --journal "$OUT/tune-$task.jsonl" --shard "$((task - first))/$count"
