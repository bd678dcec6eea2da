//! Gives the shared library a SONAME on ELF platforms, so that programs linked against
//! `target/release/libkdray.so` record `libkdray.so.0.3` (for 0.3.x) rather than the bare file
//! name. The name follows cargo-c's convention (`libNAME.so.MAJOR`, or `.so.0.MINOR` before 1.0),
//! so `cargo cinstall`, `examples/install.sh` and a plain `cargo build` all agree.
//!
//! A program linked against the build tree's library then asks the loader for
//! `libkdray.so.0.3`, so that name is made a link to `libkdray.so` beside it
//! (`target/<profile>/libkdray.so.0.3`), as an install makes it.
//!
//! Nothing else: rustc already exports only the `#[no_mangle]` functions from a cdylib
//! (tests/linking.rs checks that only `kdr_*` symbols are exported).

use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=src/build_script.rs");
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let elf = matches!(
        os.as_str(),
        "linux" | "android" | "freebsd" | "netbsd" | "openbsd" | "dragonfly"
    );
    if !elf {
        return;
    }
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").unwrap();
    let minor = std::env::var("CARGO_PKG_VERSION_MINOR").unwrap();
    let version = if major == "0" {
        format!("0.{minor}")
    } else {
        major
    };
    let soname = format!("libkdray.so.{version}");
    println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,{soname}");
    soname_link(&soname);
}

/// `<profile dir>/libkdray.so.X -> libkdray.so`, made before the library is linked. The profile
/// directory is three levels above `OUT_DIR` (`<profile>/build/kdray-<hash>/out`); anything else
/// (another build-directory layout) is left alone: the link is a convenience, not needed by
/// `cargo cinstall` or `examples/install.sh`, which install the library under its SONAME.
#[cfg(unix)]
fn soname_link(soname: &str) {
    let Some(out) = std::env::var_os("OUT_DIR").map(PathBuf::from) else {
        return;
    };
    let Some(dir) = out.ancestors().nth(3) else {
        return;
    };
    let build = out.ancestors().nth(2);
    if build.and_then(|b| b.file_name()) != Some("build".as_ref()) {
        return;
    }
    let link = dir.join(soname);
    if link.symlink_metadata().is_err() {
        // A failure here (read-only target directory, a race with another build) only costs
        // the convenience.
        let _ = std::os::unix::fs::symlink("libkdray.so", &link);
    }
}

#[cfg(not(unix))]
fn soname_link(_: &str) {}
