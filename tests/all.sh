#!/usr/bin/env bash
# Runs the whole test suite (Rust unit, integration and doc tests, the C test program, the sample
# renderer's test) once per kernel ISA this CPU can run, forcing the dispatch with KDRAY_ISA; then
# the unit and integration tests once more on the FAST kd-tree build (KDRAY_BUILD_QUALITY=fast),
# and once more with the kd-tree alone (KDRAY_STRUCTURES=kd: single rays through it too, where by
# default they walk the wide BVH).
# Usage: bash tests/all.sh [extra cargo test args]
set -euo pipefail
cd "$(dirname "$0")/.."

isas="scalar"
if [ "$(uname -m)" = "x86_64" ] && [ -r /proc/cpuinfo ]; then
  flags=$(grep -m1 '^flags' /proc/cpuinfo)
  has() { for f in "$@"; do [[ " $flags " == *" $f "* ]] || return 1; done; }
  has sse4_1 && isas="$isas sse"
  # The AVX2 and AVX-512 sets include POPCNT, BMI1 and LZCNT (cpuinfo's abm), as dispatch
  # requires them.
  wide="popcnt bmi1 abm"
  has avx2 $wide && isas="$isas avx2"
  has avx512f avx512bw avx512dq avx512vl $wide && isas="$isas avx512"
fi

echo "tests/all.sh: kernel ISAs to test: $isas"
# Scene-dependent tests that find no scene pass as "ok" (or fail under KDRAY_REQUIRE_SCENES=1, as
# .ci/run sets); tests/common/mod.rs's scene_file logs each skip here for the summary below.
skipped="${CARGO_TARGET_DIR:-target}/tmp/kdray-skipped-scenes.txt"
rm -f "$skipped"
# Each pass's wall time, for the summary at the end (the first includes compiling the tests).
passes=()
pass() {
  local name=$1 t0
  shift
  echo "=== $name ==="
  t0=$(date +%s)
  env "$@"
  passes+=("$(printf '%6d s  %s' "$(( $(date +%s) - t0 ))" "$name")")
}
first=1
for isa in $isas; do
  if [ $first = 1 ]; then
    pass "KDRAY_ISA=$isa" KDRAY_ISA=$isa cargo test "$@"
    first=0
  else
    # Doc tests do not depend on the ISA; run them once.
    pass "KDRAY_ISA=$isa" KDRAY_ISA=$isa cargo test --lib --bins --tests "$@"
  fi
done
# Every test that builds a scene with the default options builds it with FAST here (the C test
# program and the renderer too, through kdr_build_options_init): both builds must pass them all.
pass "KDRAY_BUILD_QUALITY=fast" KDRAY_BUILD_QUALITY=fast cargo test --lib --bins --tests "$@"
# And once with the kd-tree alone (KDRAY_STRUCTURES=kd), the paper's structure and the other
# single-ray walk: every path must give the same hits with it too. (The wide BVH alone, packets
# traced lane by lane through it, is built by tests/wide_bvh.rs, tests/hostile.rs and the C tests.)
pass "KDRAY_STRUCTURES=kd" KDRAY_STRUCTURES=kd cargo test --lib --bins --tests "$@"
echo "tests/all.sh: all suites passed for: $isas, on the FAST build and with the kd-tree alone"
printf '%s\n' "${passes[@]}"
if [ -s "$skipped" ]; then
  echo "tests/all.sh: $(wc -l < "$skipped") scene-dependent test runs SKIPPED (not counted above as tested):"
  sort "$skipped" | uniq -c
fi
