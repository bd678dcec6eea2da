#!/usr/bin/env bash
# Runs the C test program (c_tests/test_api.c, linked against libkdray.a) under valgrind memcheck:
# fails on any invalid access, use of uninitialised memory, or definite leak. The program is the
# one tests/c_api.rs compiles and runs; KDRAY_C_TEST_OUT makes it keep a copy.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v valgrind >/dev/null; then
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q valgrind
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
exe="$work/test_api"
KDRAY_C_TEST_OUT="$exe" cargo test -q --test c_api c_test_program_passes -- --exact
[ -x "$exe" ] || { echo ".ci/valgrind.sh: $exe was not produced" >&2; exit 1; }

mkdir -p "$work/tmp"
# Definite leaks and every memory error fail the step; "still reachable" blocks (rayon's global
# pool, thread-local error slots of threads still alive at exit) are not leaks.
status=0
valgrind --tool=memcheck --error-exitcode=1 --leak-check=full \
  --errors-for-leak-kinds=definite --show-leak-kinds=definite \
  --track-origins=yes --num-callers=30 \
  "$exe" "$work/tmp" >"$work/valgrind.log" 2>&1 || status=$?
tail -n 25 "$work/valgrind.log"
if [ "$status" != 0 ]; then
  echo ".ci/valgrind.sh: memcheck failed (exit $status); full log:" >&2
  cat "$work/valgrind.log" >&2
  exit 1
fi
echo ".ci/valgrind.sh: c_tests/test_api clean under memcheck"
