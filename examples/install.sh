#!/usr/bin/env bash
# Installs kdray like a C library, without cargo-c: builds the release library (cargo build
# --release, about a minute the first time) and installs, under PREFIX:
#   LIBDIR/libkdray.a                    static library (Rust's debug info and bitcode stripped)
#   LIBDIR/libkdray.so.X.Y.Z             shared library, SONAME libkdray.so.0.3 (0.3.x), with the
#   LIBDIR/libkdray.so.0.3, libkdray.so    links the loader and the linker look for
#   PREFIX/include/kdray.h
#   LIBDIR/pkgconfig/kdray.pc            pkg-config --cflags --libs [--static] kdray
#   LIBDIR/cmake/kdray/kdrayConfig.cmake and kdrayConfigVersion.cmake   find_package(kdray)
#
#   bash examples/install.sh [--prefix DIR] [--libdir DIR] [--destdir DIR] [--no-build]
#     --prefix DIR   where it goes (default /usr/local)
#     --libdir DIR   the library folder (default PREFIX/lib)
#     --destdir DIR  stage the files under DIR (DIR/PREFIX/...) for packaging; the paths written
#                    into kdray.pc are still PREFIX's
#     --no-build     install what target/release holds (built before with cargo build --release)
# Needs Rust (cargo), a C toolchain's binutils (objcopy, for the stripping; without it the archive
# is installed as built, ~25 MB instead of ~6) and write access to PREFIX. To uninstall, remove
# the files it lists at the end. .ci/install-test.sh runs it and builds against the result.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

prefix=/usr/local
libdir=""
destdir=""
build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) prefix=${2:?--prefix needs a folder}; shift 2 ;;
    --prefix=*) prefix=${1#*=}; shift ;;
    --libdir) libdir=${2:?--libdir needs a folder}; shift 2 ;;
    --libdir=*) libdir=${1#*=}; shift ;;
    --destdir) destdir=${2:?--destdir needs a folder}; shift 2 ;;
    --destdir=*) destdir=${1#*=}; shift ;;
    --no-build) build=0; shift ;;
    -h|--help) sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "examples/install.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done
case "$prefix" in /*) ;; *) prefix="$PWD/$prefix" ;; esac
libdir=${libdir:-$prefix/lib}
case "$libdir" in /*) ;; *) libdir="$PWD/$libdir" ;; esac
includedir="$prefix/include"
if [ -n "$destdir" ]; then
  case "$destdir" in /*) ;; *) destdir="$PWD/$destdir" ;; esac
fi

version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -n1)
description=$(sed -n 's/^description = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -n1)
IFS=. read -r major minor _ <<<"${version%%[-+]*}"
# The SONAME src/build_script.rs gives the library (cargo-c's convention).
if [ "$major" = 0 ]; then soversion="0.$minor"; else soversion="$major"; fi

if [ $build = 1 ]; then
  echo "examples/install.sh: cargo build --release (the first build takes about a minute)" >&2
  cargo build --release --manifest-path "$root/Cargo.toml"
fi
out="${CARGO_TARGET_DIR:-$root/target}/release"
for f in libkdray.a libkdray.so; do
  [ -f "$out/$f" ] || { echo "examples/install.sh: $out/$f not built (cargo build --release)" >&2; exit 1; }
done
if command -v readelf >/dev/null; then
  soname=$(readelf -d "$out/libkdray.so" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
  [ "$soname" = "libkdray.so.$soversion" ] || {
    echo "examples/install.sh: $out/libkdray.so has SONAME '$soname', expected libkdray.so.$soversion" >&2
    exit 1
  }
fi

# What a program linking the archive needs besides it: rustc's list for this toolchain.
probe=$(mktemp -d)
trap 'rm -rf "$probe"' EXIT
: >"$probe/empty.rs"
native=$(cd "$probe" && "${RUSTC:-rustc}" --crate-type staticlib --crate-name probe --print native-static-libs \
  empty.rs -o probe.a 2>&1 | sed -n 's/.*native-static-libs: //p')
native=${native:--lpthread -ldl -lm}

stage_lib="$destdir$libdir"
stage_inc="$destdir$includedir"
install -d "$stage_lib/pkgconfig" "$stage_lib/cmake/kdray" "$stage_inc"

if command -v objcopy >/dev/null; then
  # The Rust standard library's objects in the archive carry line tables and LLVM bitcode
  # (.llvmbc, for cross-language LTO); a C program has no use for either.
  objcopy --strip-debug --remove-section=.llvmbc --remove-section=.llvmcmd \
    "$out/libkdray.a" "$probe/libkdray.a"
  install -m 644 "$probe/libkdray.a" "$stage_lib/libkdray.a"
else
  echo "examples/install.sh: no objcopy: libkdray.a installed unstripped" >&2
  install -m 644 "$out/libkdray.a" "$stage_lib/libkdray.a"
fi
install -m 755 "$out/libkdray.so" "$stage_lib/libkdray.so.$version"
ln -sfn "libkdray.so.$version" "$stage_lib/libkdray.so.$soversion"
ln -sfn "libkdray.so.$soversion" "$stage_lib/libkdray.so"
install -m 644 "$root/include/kdray.h" "$stage_inc/kdray.h"
install -m 644 "$root/examples/install/kdrayConfig.cmake" \
  "$root/examples/install/kdrayConfigVersion.cmake" "$stage_lib/cmake/kdray/"
cat >"$stage_lib/pkgconfig/kdray.pc" <<EOF
prefix=$prefix
exec_prefix=\${prefix}
libdir=$libdir
includedir=$includedir

Name: kdray
Description: $description
Version: $version
Libs: -L\${libdir} -lkdray
Libs.private: $native
Cflags: -I\${includedir}
EOF
chmod 644 "$stage_lib/pkgconfig/kdray.pc"

echo "examples/install.sh: installed kdray $version into ${destdir:+$destdir (staged for) }$prefix:"
for f in "$libdir/libkdray.a" "$libdir/libkdray.so.$version" "$libdir/libkdray.so.$soversion" \
         "$libdir/libkdray.so" "$includedir/kdray.h" "$libdir/pkgconfig/kdray.pc" \
         "$libdir/cmake/kdray/kdrayConfig.cmake" "$libdir/cmake/kdray/kdrayConfigVersion.cmake"; do
  echo "  $destdir$f"
done
