#!/usr/bin/env bash
# The main job in one command: builds the library (release), compiles the sample renderer against
# the static library into target/release/render, and runs it with the given arguments (default:
# the built-in scene at 1024x1024, written to render.png).
#   bash examples/render.sh [render options]      e.g. --obj ../shared/scenes/bunny.obj --frames 10
# CXX and CXXFLAGS override the compiler and its flags.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# No cd: relative paths in the arguments (--obj, --out) stay relative to the caller's directory.
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
out="${CARGO_TARGET_DIR:-$root/target}/release"
# shellcheck disable=SC2086 # CXXFLAGS is a list of flags
"${CXX:-c++}" ${CXXFLAGS:--O3 -march=native} -std=c++17 -Wall -Wextra \
    "$root/examples/render.cpp" -I"$root/include" "$out/libkdray.a" -lpthread -ldl -lm -o "$out/render"
exec "$out/render" "$@"
