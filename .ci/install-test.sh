#!/usr/bin/env bash
# Installs kdray like a C library (cargo cinstall: static and shared library with soname, header,
# pkg-config file) into a temporary prefix, then builds c_tests/test_api.c against it through
# `pkg-config --cflags --libs kdray`, linked statically and dynamically, and runs both. Also checks
# that the header's and the library's version are Cargo.toml's.
set -euo pipefail
cd "$(dirname "$0")/.."

# cargo-c follows cargo's own releases and their minimum rustc: pin the last one that builds with
# the toolchain here (rustc 1.95).
CARGO_C_VERSION=${CARGO_C_VERSION:-0.10.24+cargo-0.98.0}
if ! command -v cargo-cinstall >/dev/null; then
  # Building cargo-c (it embeds cargo) needs OpenSSL's headers and pkg-config.
  if [ ! -f /usr/include/openssl/ssl.h ] || ! command -v pkg-config >/dev/null; then
    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q libssl-dev pkg-config
  fi
  t0=$(date +%s)
  cargo install cargo-c --version "$CARGO_C_VERSION" --locked
  echo ".ci/install-test.sh: installed cargo-c in $(( $(date +%s) - t0 )) s"
fi
command -v pkg-config >/dev/null || {
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q pkg-config
}

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
dest="$work/dest"
prefix=/usr
cargo cinstall --release --prefix="$prefix" --libdir="$prefix/lib" --destdir="$dest"

root="$dest$prefix"
echo "--- installed files:"
(cd "$dest" && find . -type f -o -type l | sort)
test -f "$root/include/kdray.h"
test -f "$root/lib/libkdray.a"
test -f "$root/lib/pkgconfig/kdray.pc"
cmp include/kdray.h "$root/include/kdray.h" || { echo "installed header is not include/kdray.h" >&2; exit 1; }
so=$(find "$root/lib" -maxdepth 1 -name 'libkdray.so.*' -type f | head -n1)
[ -n "$so" ] || { echo "no versioned libkdray.so.* installed" >&2; exit 1; }
soname=$(readelf -d "$so" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
echo "--- shared library $(basename "$so"), SONAME $soname"
[ -n "$soname" ] && [ -e "$root/lib/$soname" ] || { echo "SONAME '$soname' not installed" >&2; exit 1; }
[ -e "$root/lib/libkdray.so" ] || { echo "no libkdray.so link for -lkdray" >&2; exit 1; }

# The .pc file names the final prefix; with --destdir, point pkg-config at the staged tree.
export PKG_CONFIG_PATH="$root/lib/pkgconfig"
export PKG_CONFIG_SYSROOT_DIR="$dest"
version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n1)
pcv=$(pkg-config --modversion kdray)
[ "$pcv" = "$version" ] || { echo "kdray.pc version $pcv, Cargo.toml $version" >&2; exit 1; }
IFS=. read -r major minor patch <<<"${version%%[-+]*}"
for v in "MAJOR $major" "MINOR $minor" "PATCH $patch"; do
  set -- $v
  grep -q "^#define KDR_VERSION_$1 $2\$" "$root/include/kdray.h" \
    || { echo "kdray.h: KDR_VERSION_$1 is not $2" >&2; exit 1; }
done
echo "--- pkg-config --cflags --libs kdray: $(pkg-config --cflags --libs kdray)"
echo "--- pkg-config --static --libs kdray: $(pkg-config --static --libs kdray)"

cc=${CC:-cc}
mkdir -p "$work/tmp"
# Shared: found at run time through LD_LIBRARY_PATH (the staged prefix is not on the loader path).
$cc -std=c99 -Wall -Wextra -Werror -pedantic c_tests/test_api.c -o "$work/test_shared" \
  $(pkg-config --cflags --libs kdray)
ldd "$work/test_shared" | grep -q "$soname" || { echo "test_shared does not link $soname" >&2; exit 1; }
LD_LIBRARY_PATH="$root/lib" "$work/test_shared" "$work/tmp" | tail -n 1
# Static: the archive by path, so the linker cannot pick the shared library, plus what it needs.
libs_private=$(pkg-config --static --libs-only-l kdray | sed 's/-lkdray//')
$cc -std=c99 -Wall -Wextra -Werror -pedantic c_tests/test_api.c -o "$work/test_static" \
  $(pkg-config --cflags kdray) "$root/lib/libkdray.a" $libs_private
if ldd "$work/test_static" | grep -q libkdray; then echo "test_static links libkdray dynamically" >&2; exit 1; fi
"$work/test_static" "$work/tmp" | tail -n 1
# Both runs also checked kdr_version_string() against the header's KDR_VERSION_* (test_misc).
echo ".ci/install-test.sh: installed kdray $version builds and passes, static and shared"
