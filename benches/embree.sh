#!/usr/bin/env bash
# kdray against Intel Embree 3, side by side in one process (issue 3).
#
#   bash benches/embree.sh [options]      # options: bash benches/embree.sh --help
#   bash benches/embree.sh --smoke        # seconds: for CI
#
# Installs Debian's libembree-dev if missing, builds libkdray.a (cargo build --release),
# compiles benches/embree/bench.cpp against include/kdray.h and -lembree3, and runs it.
# Scenes come from $KDRAY_SCENES (default: ../shared/scenes beside the repository).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export KDRAY_SCENES="${KDRAY_SCENES:-$root/../shared/scenes}"

if [ ! -f /usr/include/embree3/rtcore.h ]; then
  echo "embree.sh: installing libembree-dev (Embree 3) ..." >&2
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q libembree-dev
fi
command -v c++ >/dev/null || { echo "embree.sh: needs a C++17 compiler (apt-get install g++)" >&2; exit 1; }

# KDRAY_PROFILE=profiling: the same optimised code with line tables, for perf and cachegrind
# (the release profile has no debug info).
profile=${KDRAY_PROFILE:-release}
lib="target/$profile/libkdray.a"
# KDRAY_EMBREE_PREBUILT=1 (CI's smoke runs from inside the paper bench): link the library already
# built there instead of building it again. A release build there would replace the bench
# builds' library of the same file name (target/release/deps) and make the next bench compile
# kdray again; smoke figures mean nothing, so an older build of the same tree serves.
if [ "${KDRAY_EMBREE_PREBUILT:-0}" = 1 ] && [ -f "$lib" ]; then
  echo "embree.sh: KDRAY_EMBREE_PREBUILT=1: linking the existing $lib" >&2
else
  cargo build --profile "$profile" --quiet
fi

out="$root/target/$profile/embree-bench"
# Rebuild only when the source, the header or the library changed.
if [ ! -x "$out" ] || [ benches/embree/bench.cpp -nt "$out" ] || [ include/kdray.h -nt "$out" ] \
   || [ "$lib" -nt "$out" ]; then
  # Plain -O2 without -march: the harness code (ray set-up, shadow rays) is the same for both
  # libraries, each of which picks its own ISA at run time.
  c++ -std=c++17 -O2 -g -Wall -Wextra -pthread -I include \
    benches/embree/bench.cpp "$lib" -lembree3 -lpthread -ldl -lm \
    -o "$out"
fi
exec "$out" "$@"
