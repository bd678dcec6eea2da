#!/usr/bin/env bash
# The main job in one command: builds the library (release), compiles the sample renderer against
# the static library into target/release/render (again only when its sources or the library
# changed), and runs it with the given arguments (default: the built-in scene at 1024x1024,
# written to render.png). Says on stderr what it builds; --help runs a current renderer at once.
#   bash examples/render.sh [render options]      e.g. --obj ../shared/scenes/bunny.obj --frames 10
# CXX and CXXFLAGS override the compiler and its flags.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# No cd: relative paths in the arguments (--obj, --out) stay relative to the caller's directory.
out="${CARGO_TARGET_DIR:-$root/target}/release"
lib="$out/libkdray.a"
bin="$out/render"
sources=("$root/examples/render.cpp" "$root/examples/png.h" "$root/include/kdray.h")
# Whether the renderer is older than its sources (or the library), or missing.
stale() {
  [ -x "$bin" ] || return 0
  for f in "${sources[@]}" "$lib"; do [ "$f" -nt "$bin" ] && return 0; done
  return 1
}
# --help needs no build when the renderer is current.
case " $* " in
  *" --help "*|*" -h "*) stale || exec "$bin" "$@" ;;
esac
# Progress goes to stderr, the renderer's report to stdout.
if [ ! -f "$lib" ]; then
  echo "render.sh: building the library first (cargo build --release; the first build takes about a minute)" >&2
  cargo build --release --manifest-path "$root/Cargo.toml"
elif [ -n "$(find "$root/src" "$root/Cargo.toml" "$root/Cargo.lock" -newer "$lib" -print -quit)" ]; then
  echo "render.sh: sources changed, rebuilding the library (cargo build --release, up to a minute)" >&2
  cargo build --release --manifest-path "$root/Cargo.toml"
else
  cargo build --release --quiet --manifest-path "$root/Cargo.toml"
fi
if stale; then
  echo "render.sh: compiling examples/render.cpp into $bin" >&2
  # shellcheck disable=SC2086 # CXXFLAGS is a list of flags
  "${CXX:-c++}" ${CXXFLAGS:--O3 -march=native} -std=c++17 -Wall -Wextra \
      "$root/examples/render.cpp" -I"$root/include" "$lib" -lpthread -ldl -lm -o "$bin"
fi
exec "$bin" "$@"
