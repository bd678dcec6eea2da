#!/usr/bin/env bash
# Installs kdray the two ways the README documents, each into a temporary prefix, and builds
# against each install as a C or C++ project would:
#   1. cargo-c (.ci/tools.sh installs the pinned version when missing), then the README's
#      `cargo cinstall --release --prefix=...`, staged with --destdir;
#   2. the script: `bash examples/install.sh --prefix DIR`.
# For each install: the files are there (libkdray.a; libkdray.so.X.Y.Z with its SONAME and
# libkdray.so links; kdray.h, identical to include/kdray.h; kdray.pc; the CMake package), the
# shared library exports only kdr_* symbols, the versions are Cargo.toml's; c_tests/test_api.c
# builds through `pkg-config --cflags --libs kdray`, linked dynamically and statically, and
# passes; examples/cmake builds with cmake against it (kdray::kdray and kdray::kdray_static) and
# the renderer it makes runs.
#   CARGO_C_VERSION=...     another cargo-c version
#   KDRAY_INSTALL_ONLY=script|cargo-c   one of the two routes (default both)
set -euo pipefail
# Whether `ldd FILE` mentions TEXT. Not `ldd | grep -q`: grep leaves at the first match, ldd may
# then die of SIGPIPE, and pipefail makes the pipeline fail although it matched.
ldd_has() { local out; out=$(ldd "$1" 2>&1 || true); grep -qF -- "$2" <<<"$out"; }
cd "$(dirname "$0")/.."
start=$(date +%s)
say() { echo "--- .ci/install-test.sh ($(( $(date +%s) - start )) s): $*"; }

apt_install() {
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$@"
}
need=""
command -v pkg-config >/dev/null || need="$need pkg-config"
command -v cmake >/dev/null || need="$need cmake"
command -v nm >/dev/null && command -v readelf >/dev/null || need="$need binutils"
[ -z "$need" ] || apt_install $need

routes=${KDRAY_INSTALL_ONLY:-cargo-c script}
version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n1)
IFS=. read -r major minor patch <<<"${version%%[-+]*}"
cc=${CC:-cc}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/tmp"

# check NAME ROOT [SYSROOT]: ROOT is the prefix as staged (SYSROOT + prefix; SYSROOT for a
# --destdir install, whose kdray.pc names the final prefix).
check() {
  local name=$1 root=$2 sysroot=${3:-}
  say "$name: installed files"
  (cd "$root" && find . \( -type f -o -type l \) | sort | sed 's/^/    /')
  cmp include/kdray.h "$root/include/kdray.h" || { echo "$name: installed header is not include/kdray.h" >&2; exit 1; }
  # The libdir: lib/ (examples/install.sh), lib/<multiarch>/ (cargo-c's default on Debian).
  local lib
  lib=$(dirname "$(find "$root" -name libkdray.a | head -n1)")
  test -f "$lib/libkdray.a"
  test -f "$lib/pkgconfig/kdray.pc"
  local config
  config=$(find "$root" -name kdrayConfig.cmake | head -n1)
  [ -n "$config" ] && [ -f "$(dirname "$config")/kdrayConfigVersion.cmake" ] \
    || { echo "$name: no CMake package (kdrayConfig.cmake, kdrayConfigVersion.cmake)" >&2; exit 1; }
  local so soname
  so=$(find "$lib" -maxdepth 1 -name 'libkdray.so.*' -type f | head -n1)
  [ -n "$so" ] || { echo "$name: no versioned libkdray.so.* installed" >&2; exit 1; }
  soname=$(readelf -d "$so" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
  echo "    ${lib#"$root"/}: shared library $(basename "$so"), SONAME $soname, archive $(du -h "$lib/libkdray.a" | cut -f1)"
  [ -n "$soname" ] && [ -e "$lib/$soname" ] || { echo "$name: SONAME '$soname' not installed" >&2; exit 1; }
  [ -e "$lib/libkdray.so" ] || { echo "$name: no libkdray.so link for -lkdray" >&2; exit 1; }
  local foreign
  foreign=$(nm -D --defined-only "$so" | awk '$3 !~ /^kdr_/ {print $3}')
  [ -z "$foreign" ] || { echo "$name: $so exports more than kdr_*: $foreign" >&2; exit 1; }

  export PKG_CONFIG_PATH="$lib/pkgconfig"
  if [ -n "$sysroot" ]; then export PKG_CONFIG_SYSROOT_DIR="$sysroot"; else unset PKG_CONFIG_SYSROOT_DIR; fi
  local pcv
  pcv=$(pkg-config --modversion kdray)
  [ "$pcv" = "$version" ] || { echo "$name: kdray.pc version $pcv, Cargo.toml $version" >&2; exit 1; }
  for v in "MAJOR $major" "MINOR $minor" "PATCH $patch"; do
    set -- $v
    grep -q "^#define KDR_VERSION_$1 $2\$" "$root/include/kdray.h" \
      || { echo "$name: kdray.h: KDR_VERSION_$1 is not $2" >&2; exit 1; }
  done
  echo "    pkg-config --cflags --libs kdray: $(pkg-config --cflags --libs kdray)"
  echo "    pkg-config --static --libs kdray: $(pkg-config --static --libs kdray)"

  say "$name: c_tests/test_api.c through pkg-config, shared and static"
  local exe="$work/$name-test"
  # Shared: found at run time through LD_LIBRARY_PATH (the prefix is not on the loader's path).
  $cc -std=c99 -Wall -Wextra -Werror -pedantic c_tests/test_api.c -o "$exe-shared" \
    $(pkg-config --cflags --libs kdray)
  ldd_has "$exe-shared" "$soname" || { echo "$name: test_shared does not link $soname" >&2; exit 1; }
  LD_LIBRARY_PATH="$lib" "$exe-shared" "$work/tmp" | tail -n 1 | sed 's/^/    shared: /'
  # Static: the archive by path, so the linker cannot pick the shared library, plus what it needs.
  local libs_private
  libs_private=$(pkg-config --static --libs-only-l kdray | sed 's/-lkdray//')
  $cc -std=c99 -Wall -Wextra -Werror -pedantic c_tests/test_api.c -o "$exe-static" \
    $(pkg-config --cflags kdray) "$lib/libkdray.a" $libs_private
  if ldd_has "$exe-static" libkdray; then echo "$name: test_static links libkdray dynamically" >&2; exit 1; fi
  "$exe-static" "$work/tmp" | tail -n 1 | sed 's/^/    static: /'
  # Both runs also checked kdr_version_string() against the header's KDR_VERSION_* (test_misc).

  for kind in shared static; do
    say "$name: examples/cmake with cmake, $kind"
    local build="$work/$name-cmake-$kind"
    local static=OFF
    [ $kind = static ] && static=ON
    cmake -S examples/cmake -B "$build" -DCMAKE_PREFIX_PATH="$root" -DKDRAY_STATIC=$static \
      >"$build.log" 2>&1 || { cat "$build.log" >&2; exit 1; }
    grep -- "-- kdray $version from $(dirname "$config")" "$build.log" | sed 's/^/    /' \
      || { cat "$build.log" >&2; echo "$name: cmake found another kdray" >&2; exit 1; }
    cmake --build "$build" -j 2 >>"$build.log" 2>&1 || { cat "$build.log" >&2; exit 1; }
    if [ $kind = shared ]; then
      ldd_has "$build/render" "$soname => $lib/" \
        || { ldd "$build/render" >&2; echo "$name: render does not load $lib/$soname" >&2; exit 1; }
    elif ldd_has "$build/render" libkdray; then
      echo "$name: the static render links libkdray dynamically" >&2; exit 1
    fi
    # The shared build finds the library through the RPATH CMake gives its build tree.
    "$build/render" --size 48 --frames 1 --out "$work/$name-$kind.png" | tail -n 2 | sed 's/^/    /'
    test -s "$work/$name-$kind.png"
  done
}

for route in $routes; do
  case $route in
    cargo-c)
      # The pinned cargo-c, if missing (.ci/tools.sh says which version and how it is built).
      bash .ci/tools.sh cargo-c
      dest="$work/cargo-c-dest"
      prefix=/usr/local
      t0=$(date +%s)
      cargo cinstall --release --prefix="$prefix" --destdir="$dest"
      say "cargo cinstall took $(( $(date +%s) - t0 )) s"
      check cargo-c "$dest$prefix" "$dest"
      ;;
    script)
      prefix="$work/script-prefix"
      t0=$(date +%s)
      bash examples/install.sh --prefix "$prefix"
      say "examples/install.sh took $(( $(date +%s) - t0 )) s"
      check script "$prefix"
      ;;
    *) echo ".ci/install-test.sh: unknown route '$route'" >&2; exit 2 ;;
  esac
done
say "kdray $version installed ($routes) builds and passes: pkg-config and CMake, static and shared"
