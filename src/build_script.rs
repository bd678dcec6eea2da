//! Gives the shared library a SONAME on ELF platforms, so that programs linked against
//! `target/release/libkdray.so` record `libkdray.so.0.1` (for 0.1.x) rather than the bare file
//! name. The name follows cargo-c's convention (`libNAME.so.MAJOR`, or `.so.0.MINOR` before 1.0),
//! so `cargo cinstall`, `examples/install.sh` and a plain `cargo build` all agree.
//!
//! Nothing else: rustc already exports only the `#[no_mangle]` functions from a cdylib
//! (tests/linking.rs checks that only `kdr_*` symbols are exported).

fn main() {
    println!("cargo:rerun-if-changed=src/build_script.rs");
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let elf = matches!(
        os.as_str(),
        "linux" | "android" | "freebsd" | "netbsd" | "openbsd" | "dragonfly"
    );
    if elf {
        let major = std::env::var("CARGO_PKG_VERSION_MAJOR").unwrap();
        let minor = std::env::var("CARGO_PKG_VERSION_MINOR").unwrap();
        let version = if major == "0" {
            format!("0.{minor}")
        } else {
            major
        };
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libkdray.so.{version}");
    }
}
