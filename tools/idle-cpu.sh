#!/usr/bin/env bash
# Idle CPU of the process graph: what the processes burn while the robot is moving.
#
# Runs the default scene as the graph, stalls the simulated robot (SIGSTOP) after its first
# cycle so that every other process waits for it, and reads each process's CPU time
# (utime + stime from /proc/PID/stat) over a window of WINDOW_S seconds. Then it lets the robot
# go on and the episode finish.
#
#   cargo build --release --workspace && tools/idle-cpu.sh [WINDOW_S]
# (BIN=DIR takes the binaries from DIR instead of target/release.)
set -euo pipefail
cd "$(dirname "$0")/.."
window=${1:-10}
bin=${BIN:-target/release}
out=$(mktemp -d /tmp/dlograsp-idle.XXXXXX)
trap 'rm -rf "$out"' EXIT

# A graph file for the default scene, with a move deadline longer than the window.
"$bin/dlograsp" run --out "$out/first" > /dev/null
sed -e "s/^move_ms = .*/move_ms = $(( (window + 30) * 1000 ))/" \
    -e "s/^prefix = .*/prefix = \"idle_cpu_$$\"/" "$out/first/graph.toml" > "$out/graph.toml"
grep -q "^move_ms = $(( (window + 30) * 1000 ))" "$out/graph.toml"

"$bin/dlograsp" run --graph "$out/graph.toml" --out "$out/run" > "$out/run.log" 2>&1 &
launcher=$!

# The robot's pid, once the graph is up (its first report is sent at start).
robot=""
for _ in $(seq 1 200); do
  robot=$(pgrep -P "$launcher" -x sim-robot || true)
  [ -n "$robot" ] && grep -q "^cycle 1/" "$out/run.log" 2>/dev/null && break
  sleep 0.05
done
[ -n "$robot" ] || { echo "no sim-robot child of $launcher" >&2; cat "$out/run.log" >&2; exit 1; }
kill -STOP "$robot"
sleep 0.5

ticks() { awk '{ print $14 + $15 }' "/proc/$1/stat"; }
hz=$(getconf CLK_TCK)
declare -A before
pids=$(pgrep -P "$launcher" | grep -v "^$robot$")
for p in $pids; do before[$p]=$(ticks "$p"); done
sleep "$window"
total=0
printf '%-20s %10s\n' process "CPU %"
for p in $pids; do
  d=$(( $(ticks "$p") - ${before[$p]} ))
  total=$(( total + d ))
  printf '%-20s %10.1f\n' "$(cat /proc/$p/comm)" "$(echo "100 * $d / $hz / $window" | bc -l)"
done
printf '%-20s %10.1f\n' "all (one core = 100)" "$(echo "100 * $total / $hz / $window" | bc -l)"
kill -CONT "$robot"
wait "$launcher" || { echo "the episode did not end cleanly:" >&2; tail -5 "$out/run.log" >&2; exit 1; }
