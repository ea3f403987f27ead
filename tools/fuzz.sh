#!/usr/bin/env bash
# Fuzzes every parser of outside input (fuzz/: capture JSON, mask/RGB PNG, depth .npy, spline
# JSON, method TOML, graph.toml, the models' manifest, recordings, shared-memory payloads, the
# ros-adapter's ROS messages) for SECONDS_PER_TARGET each (default 10). Exit status 0 means no
# target panicked or broke a property; a failing input is left in fuzz/artifacts/<target>/.
#
# With nightly (`cargo +nightly`): cargo-fuzz (pinned, installed into .cache/cargo-fuzz when
# missing) builds the libFuzzer targets once and runs each with -max_total_time. Without
# nightly: the same target bodies on the stable toolchain, replaying the corpus plus seeded
# random mutations (not coverage-guided; see fuzz/tests/replay.rs).
#
# `--stable` takes the stable replay even where nightly is: it shares the project's target
# folder (CI builds the project first), where a cold cargo-fuzz build of the targets' ~340
# crates takes 20 to 40 minutes on 2 cores (libFuzzer instrumentation, one codegen unit).
#
#   tools/fuzz.sh [--stable] [SECONDS_PER_TARGET] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
STABLE=0
if [[ ${1:-} == --stable ]]; then
  STABLE=1
  shift
fi
SECONDS_PER_TARGET=${1:-10}
shift || true
CARGO_FUZZ_VERSION=0.13.1
TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}/fuzz
# The working corpus grows as libFuzzer finds new inputs: kept out of git (the committed seeds
# in fuzz/corpus/ are read-only inputs here).
WORK=$TARGET_DIR/corpus
SCRATCH_BASE=/tmp
[[ -d /dev/shm && -w /dev/shm ]] && SCRATCH_BASE=/dev/shm
export DLOGRASP_FUZZ_SCRATCH
DLOGRASP_FUZZ_SCRATCH=$(mktemp -d "$SCRATCH_BASE/dlograsp-fuzz.XXXXXX")
trap 'rm -rf "$DLOGRASP_FUZZ_SCRATCH"' EXIT

mapfile -t ALL < <(sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | tail -n +2)
if [[ $# -gt 0 ]]; then TARGETS=("$@"); else TARGETS=("${ALL[@]}"); fi

# The repository's own files that seed a target besides fuzz/corpus/<target>.
repository_seeds() {
  case $1 in
    method_config) echo "$ROOT/configs" ;;
  esac
}

if [[ $STABLE == 1 ]] || ! cargo +nightly --version >/dev/null 2>&1; then
  if [[ $STABLE == 1 ]]; then
    echo "fuzz: --stable: the stable replay of the targets, not libFuzzer"
  else
    echo "fuzz: NO NIGHTLY TOOLCHAIN: falling back to the stable replay of the same targets"
  fi
  echo "fuzz: (committed corpus + repository seeds + seeded random mutations; not coverage-guided)"
  # About what a target's body runs in the given seconds in a debug build, fixed so that a
  # failure reproduces with the same DLOGRASP_FUZZ_SEED.
  export DLOGRASP_FUZZ_MUTATIONS=${DLOGRASP_FUZZ_MUTATIONS:-$((SECONDS_PER_TARGET * 200))}
  start=$(date +%s)
  cargo test --manifest-path fuzz/Cargo.toml --no-default-features --locked \
    --target-dir "${CARGO_TARGET_DIR:-$ROOT/target}" --test replay -- "${TARGETS[@]}"
  echo "fuzz: stable replay, $DLOGRASP_FUZZ_MUTATIONS mutations per target: $(($(date +%s) - start)) s"
  exit 0
fi

CARGO_FUZZ=$ROOT/.cache/cargo-fuzz/bin/cargo-fuzz
if [[ "$("$CARGO_FUZZ" --version 2>/dev/null)" != "cargo-fuzz $CARGO_FUZZ_VERSION" ]]; then
  echo "fuzz: installing cargo-fuzz $CARGO_FUZZ_VERSION into .cache/cargo-fuzz"
  cargo install --locked --quiet cargo-fuzz --version "$CARGO_FUZZ_VERSION" \
    --root "$ROOT/.cache/cargo-fuzz"
fi
export PATH=$ROOT/.cache/cargo-fuzz/bin:$PATH

cd fuzz
start=$(date +%s)
echo "fuzz: building ${#TARGETS[@]} targets (libFuzzer, AddressSanitizer, release with debug assertions)"
cargo +nightly fuzz build --target-dir "$TARGET_DIR"
echo "fuzz: built in $(($(date +%s) - start)) s"

failed=()
for t in "${TARGETS[@]}"; do
  mkdir -p "$WORK/$t" "corpus/$t"
  seeds=("corpus/$t")
  extra=$(repository_seeds "$t")
  [[ -n $extra ]] && seeds+=("$extra")
  log=$TARGET_DIR/$t.log
  echo "fuzz: $t for ${SECONDS_PER_TARGET} s"
  if cargo +nightly fuzz run --target-dir "$TARGET_DIR" "$t" "$WORK/$t" "${seeds[@]}" -- \
    -max_total_time="$SECONDS_PER_TARGET" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 >"$log" 2>&1; then
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    units=$(find "$WORK/$t" -type f | wc -l)
    echo "fuzz: $t ok: $execs runs, $rate/s, corpus $units inputs"
  else
    echo "fuzz: $t FAILED (log: $log)"
    grep -E "panicked|ERROR|SUMMARY|Test unit written" "$log" | head -20 || tail -30 "$log"
    failed+=("$t")
  fi
done
if [[ ${#failed[@]} -gt 0 ]]; then
  echo "fuzz: failed: ${failed[*]}"
  exit 1
fi
echo "fuzz: every target ran ${SECONDS_PER_TARGET} s without a failure ($(($(date +%s) - start)) s in all)"
