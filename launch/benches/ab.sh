#!/usr/bin/env bash
# A/B of every runner and study: the same commands with two builds of emslev, alternated,
# each the best wall time of ROUNDS. Usage:
#
#   launch/benches/ab.sh BEFORE_BIN_DIR AFTER_BIN_DIR [ROUNDS] [PATTERN]
#
# (PATTERN: only the commands whose name matches this grep -E pattern.)
# (a BIN_DIR holds `emslev` and the node binaries: `target/release` of a build;
# to build an older commit beside this checkout:
#   git worktree add /tmp/before COMMIT && (cd /tmp/before && cargo build --release --workspace)
# then BEFORE_BIN_DIR=/tmp/before/target/release.)
# Prints one table row per command (Markdown) with both times and after/before.
set -euo pipefail
before=${1:?before bin dir}
after=${2:?after bin dir}
rounds=${3:-3}
pattern=${4:-.}
here=$(cd "$(dirname "$0")/../.." && pwd)
sc=$here/scenarios
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The guideway rows' load as it was measured: 500 km/h on an ideal supply (the bundled file now
# runs at 100 km/h on a 3 kV chopper, which builds before issue 27 do not know).
sed -e '/^\[actuator\]/,/^$/d' -e 's/^speed_m_s = .*/speed_m_s = 138.9/' \
  "$sc/guideway-simply-supported.toml" > "$work/guideway-simply-supported.toml"

# name | arguments (the scenario files are this checkout's)
cmds=(
  "simulate tick, coupled 60 s|simulate $sc/ch8-coupled.toml --engine tick --set sim.duration_s=60 --json"
  "simulate reference, coupled 20 s|simulate $sc/ch8-coupled.toml --engine reference --set sim.duration_s=20 --json"
  "run 4 processes, coupled 10 s|run $sc/ch8-coupled.toml --set sim.duration_s=10 --out $work/r.mcap --json"
  "run inproc, coupled 10 s|run $sc/ch8-coupled.toml --transport inproc --set sim.duration_s=10 --out $work/i.mcap --json"
  "run 4 processes, guideway 2 s|run $work/guideway-simply-supported.toml --set sim.duration_s=2 --out $work/g.mcap --json"
  "study delay, ch6-pd|study delay $sc/ch6-pd.toml --json"
  "study sweep 100 points (tick)|study sweep $sc/ch6-pd.toml --grid controller.kp=16000:25000:10 --grid controller.kd=20000:40000:10 --engine tick --csv $work/s.csv --json"
  "study basin 12x12|study basin $sc/ch6-pd.toml --gap 0.005:0.025:12 --gap-rate -0.5:0.5:12 --json"
  "study speed 4 speeds, guideway|study speed $work/guideway-simply-supported.toml --speed 100:700:4 --json"
  "study interaction, coupled|study interaction $sc/ch8-coupled.toml --json"
)

best() { # bin_dir, args...: best wall seconds of one run
  local bin=$1
  shift
  rm -f "$work"/*.mcap "$work"/*.csv
  local t0 t1
  t0=$(date +%s.%N)
  "$bin/emslev" "$@" >/dev/null 2>"$work/err" || {
    echo "FAILED: $bin/emslev $*" >&2
    tail -3 "$work/err" >&2
    return 1
  }
  t1=$(date +%s.%N)
  echo "$t1 - $t0" | bc
}

echo "| command | before (s) | after (s) | after/before |"
echo "|---|---|---|---|"
for c in "${cmds[@]}"; do
  name=${c%%|*}
  args=${c#*|}
  echo "$name" | grep -Eq -- "$pattern" || continue
  b=999999
  a=999999
  for _ in $(seq "$rounds"); do
    # shellcheck disable=SC2086
    x=$(best "$before" $args) || x=999999
    # shellcheck disable=SC2086
    y=$(best "$after" $args) || y=999999
    b=$(echo "if ($x < $b) $x else $b" | bc)
    a=$(echo "if ($y < $a) $y else $a" | bc)
  done
  printf '| %s | %.3f | %.3f | %.2f |\n' "$name" "$b" "$a" "$(echo "scale=4; $a / $b" | bc)"
done
