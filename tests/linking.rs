//! The shared library as a C program's linker and loader see it: its SONAME, and the symbols it
//! exports (only the `kdr_*` functions of include/kdray.h, all of them); and the CMake package's
//! version file agreeing with Cargo.toml.
//!
//! Which library: the `libkdray.so` cargo built beside this test's executable, in
//! `target/<profile>/deps/` (see tests/c_api.rs for why that one); `KDRAY_CDYLIB` overrides the
//! path (e.g. `target/release/libkdray.so`). The SONAME and the export list come from the build
//! script's and rustc's link arguments, the same in every profile. Needs binutils (`nm`,
//! `readelf`); without them the checks say they are skipped.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cdylib() -> PathBuf {
    if let Some(p) = std::env::var_os("KDRAY_CDYLIB") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let lib = exe.parent().unwrap().join("libkdray.so");
    assert!(
        lib.is_file(),
        "{} not found: the cdylib crate type should be built with the library \
         (or set KDRAY_CDYLIB)",
        lib.display()
    );
    lib
}

/// The output of `tool args...`, or `None` (after saying so) if the tool is not installed.
fn tool(tool: &str, args: &[&str], lib: &Path) -> Option<String> {
    match Command::new(tool).args(args).arg(lib).output() {
        Ok(out) => {
            assert!(
                out.status.success(),
                "{tool} {args:?} {} failed: {}",
                lib.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            Some(String::from_utf8(out.stdout).unwrap())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            eprintln!("skipped: {tool} not found (install binutils)");
            None
        }
        Err(e) => panic!("cannot run {tool}: {e}"),
    }
}

/// The SONAME cargo-c gives a library of this version, which src/build_script.rs copies:
/// `libkdray.so.MAJOR`, before 1.0 `libkdray.so.0.MINOR`.
fn expected_soname() -> String {
    match (
        env!("CARGO_PKG_VERSION_MAJOR"),
        env!("CARGO_PKG_VERSION_MINOR"),
    ) {
        ("0", minor) => format!("libkdray.so.0.{minor}"),
        (major, _) => format!("libkdray.so.{major}"),
    }
}

#[test]
#[cfg(target_os = "linux")]
fn shared_library_has_the_soname() {
    let lib = cdylib();
    let Some(dynamic) = tool("readelf", &["-d"], &lib) else {
        return;
    };
    let soname: Vec<&str> = dynamic
        .lines()
        .filter(|l| l.contains("(SONAME)"))
        .filter_map(|l| l.split('[').nth(1)?.strip_suffix(']'))
        .collect();
    assert_eq!(
        soname,
        [expected_soname().as_str()],
        "{}:\n{dynamic}",
        lib.display()
    );
}

/// A program linked against the build tree's `libkdray.so` asks for its SONAME, so the build
/// script makes that name a link to it in `target/<profile>/`.
#[test]
#[cfg(target_os = "linux")]
fn build_tree_has_the_soname_link() {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap();
    let link = profile_dir.join(expected_soname());
    let target = std::fs::read_link(&link)
        .unwrap_or_else(|e| panic!("{} is not a link: {e}", link.display()));
    assert_eq!(target, Path::new("libkdray.so"), "{}", link.display());
}

/// The functions include/kdray.h declares.
fn declared_functions() -> BTreeSet<String> {
    let header = std::fs::read_to_string(root().join("include/kdray.h")).unwrap();
    let mut names = BTreeSet::new();
    for line in header.lines() {
        // Declarations are `<type> kdr_name(` at the start of a line (cbindgen's style);
        // comments and macros do not start that way, nor do the header's own inline functions
        // (no symbol: they call the `_sized` entry points) and their bodies.
        let t = line.trim_start();
        if t.starts_with('*')
            || t.starts_with("/*")
            || t.starts_with('#')
            || t.starts_with("static inline ")
            || t.starts_with("return ")
        {
            continue;
        }
        if let Some(i) = t.find("kdr_")
            && let Some(len) = t[i..].find('(')
        {
            let name = &t[i..i + len];
            if name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
                names.insert(name.to_string());
            }
        }
    }
    names
}

#[test]
#[cfg(target_os = "linux")]
fn shared_library_exports_only_the_kdr_functions() {
    let lib = cdylib();
    let Some(symbols) = tool("nm", &["-D", "--defined-only"], &lib) else {
        return;
    };
    // `ADDRESS TYPE NAME`; versioned names (`name@VERSION`) are not expected either.
    let exported: BTreeSet<String> = symbols
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .map(str::to_string)
        .collect();
    let foreign: Vec<&String> = exported.iter().filter(|s| !s.starts_with("kdr_")).collect();
    assert!(
        foreign.is_empty(),
        "{} exports symbols other than kdr_*: {foreign:?}",
        lib.display()
    );
    let declared = declared_functions();
    assert!(
        declared.len() >= 10,
        "too few functions found in kdray.h: {declared:?}"
    );
    assert_eq!(
        exported,
        declared,
        "{}: exported (left) and declared in include/kdray.h (right) differ",
        lib.display()
    );
}

#[test]
fn cmake_package_version_is_cargo_version() {
    let path = root().join("examples/install/kdrayConfigVersion.cmake");
    let text = std::fs::read_to_string(&path).unwrap();
    let version = text
        .lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("set(PACKAGE_VERSION \"")?
                .strip_suffix("\")")
        })
        .unwrap_or_else(|| panic!("no set(PACKAGE_VERSION \"...\") in {}", path.display()));
    assert_eq!(
        version,
        env!("CARGO_PKG_VERSION"),
        "{} names another version than Cargo.toml",
        path.display()
    );
}

/// Every `find_package(kdray X.Y ...)` a user copies (examples/cmake, the README) asks for this
/// version's major.minor: before 1.0 another minor is incompatible (the SONAME's rule), so an
/// older request fails to configure against the installed package.
#[test]
fn find_package_requests_name_the_cargo_version() {
    let want: String = env!("CARGO_PKG_VERSION")
        .split('.')
        .take(2)
        .collect::<Vec<_>>()
        .join(".");
    for file in ["examples/cmake/CMakeLists.txt", "README.md"] {
        let text = std::fs::read_to_string(root().join(file)).unwrap();
        let requests: Vec<&str> = text
            .lines()
            .filter_map(|l| l.trim().strip_prefix("find_package(kdray "))
            .collect();
        assert!(
            !requests.is_empty(),
            "{file} has no find_package(kdray X.Y ...)"
        );
        for r in requests {
            let version = r.split([' ', ')']).next().unwrap();
            assert_eq!(version, want, "{file}: find_package(kdray {r}");
        }
    }
}
