#!/usr/bin/env bash
# Runs each fuzz target (fuzz/fuzz_targets) for a bounded time with cargo fuzz (libFuzzer + ASan).
# Usage: .ci/fuzz.sh [SECONDS_PER_TARGET (default 60)] [TARGET...]
# cargo fuzz needs nightly-only rustc flags (-Z sanitizer); on the stable toolchain here
# RUSTC_BOOTSTRAP=1 unlocks them. Grown corpora go to fuzz/corpus/ (not committed); the committed
# seeds are in fuzz/seeds/, and past findings in fuzz/regressions/ (replayed first, as part of the
# corpus). A finding is left in fuzz/artifacts/<target>/ and fails the script.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(obj_loader mesh_trace)

# cargo-fuzz, if missing (.ci/tools.sh says from where).
bash .ci/tools.sh cargo-fuzz
export RUSTC_BOOTSTRAP=1
# rayon's global pool is never joined; fuzz/lsan.supp says which start-up allocations of its
# threads LeakSanitizer may report at exit, and why. Everything else is still a finding.
export LSAN_OPTIONS="suppressions=$PWD/fuzz/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t" "fuzz/regressions/$t"
  echo "=== .ci/fuzz.sh: $t for ${secs} s ==="
  # -timeout: an input that takes over 10 s is a hang; -rss_limit_mb: a build that tries to hold
  # gigabytes for a few bytes of input is a bug too. -max_len keeps OBJ files small.
  nice -n "${FUZZ_NICE:-10}" cargo fuzz run "$t" "fuzz/corpus/$t" "fuzz/seeds/$t" "fuzz/regressions/$t" -- \
    -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -max_len=4096 -print_final_stats=1
done
echo ".ci/fuzz.sh: no findings in ${targets[*]}"
