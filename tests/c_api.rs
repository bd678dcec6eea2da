//! The C side of the contract: `c_tests/test_api.c` compiled with the host's C compiler, linked
//! against the static library, and run; and `include/kdray.h` compiled alone as C99 and C++17.
//!
//! Where the static library comes from: the crate's `crate-type` includes "staticlib", and cargo
//! builds the library target once, with all its crate types, before any integration test that
//! depends on it (this one does, through `kdray::`). So in a plain `cargo test` the freshly built
//! `libkdray.a` is beside this test's executable, in `target/<profile>/deps/` (the copy in
//! `target/<profile>/` is refreshed only by `cargo build`). `KDRAY_STATICLIB` overrides the path.
//!
//! `KDRAY_C_TEST_OUT=PATH` keeps a copy of the compiled C99 test program at `PATH`, so that
//! `.ci/valgrind.sh` can run the very binary this test ran under memcheck.

use std::path::{Path, PathBuf};
use std::process::Command;

const STRICT: [&str; 4] = ["-Wall", "-Wextra", "-Werror", "-pedantic"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The host triple, from rustc (build-script variables such as `TARGET` are not set for tests).
fn host() -> String {
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let out = Command::new(&rustc)
        .arg("-vV")
        .output()
        .unwrap_or_else(|e| panic!("cannot run `{rustc} -vV` to find the host triple: {e}"));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("`rustc -vV` printed no host line")
        .trim()
        .to_string()
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kdray-c-api-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The host's C (or C++) compiler, through `cc`, configured explicitly.
fn compiler(cpp: bool, out: &Path) -> cc::Tool {
    let host = host();
    cc::Build::new()
        .cpp(cpp)
        .target(&host)
        .host(&host)
        .opt_level(0)
        .debug(false)
        .out_dir(out)
        .cargo_metadata(false)
        .try_get_compiler()
        .unwrap_or_else(|e| {
            panic!(
                "no {} compiler found for {host} (install gcc/clang or set {}): {e}",
                if cpp { "C++" } else { "C" },
                if cpp { "CXX" } else { "CC" }
            )
        })
}

fn run(mut cmd: Command, what: &str) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run {cmd:?}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{text}",
        out.status
    );
    text
}

fn staticlib() -> PathBuf {
    if let Some(p) = std::env::var_os("KDRAY_STATICLIB") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    // `cargo test` writes the fresh archive into deps/ and only `cargo build` copies it one folder
    // up, so the copy up there may be stale: take the one in deps/.
    let lib = deps.join("libkdray.a");
    assert!(
        lib.is_file(),
        "{} not found: the staticlib crate type should be built with the library \
         (or set KDRAY_STATICLIB)",
        lib.display()
    );
    lib
}

/// Compiles `c_tests/test_api.c` (as C99, or as C++17 to check the header in real C++ use),
/// links it against the static library, runs it, and checks its verdict.
fn build_and_run_test_program(cpp: bool) {
    let out = out_dir(if cpp { "prog-cpp" } else { "prog" });
    let cc = compiler(cpp, &out);
    let exe = out.join("test_api");
    let mut cmd = cc.to_command();
    cmd.arg(if cpp { "-std=c++17" } else { "-std=c99" })
        .args(STRICT)
        .arg("-I")
        .arg(root().join("include"));
    if cpp {
        cmd.args(["-x", "c++"]);
    }
    cmd.arg(root().join("c_tests/test_api.c"));
    if cpp {
        cmd.args(["-x", "none"]);
    }
    cmd.arg("-o")
        .arg(&exe)
        .arg(staticlib())
        .args(["-lpthread", "-ldl", "-lm"]);
    run(cmd, "compiling c_tests/test_api.c");
    let mut prog = Command::new(&exe);
    prog.arg(&out);
    let text = run(prog, "c_tests/test_api");
    print!("{text}");
    let last = text.lines().last().unwrap_or("");
    let ok = last
        .strip_suffix(" passed, 0 failed")
        .is_some_and(|n| n.parse::<u32>().is_ok_and(|n| n > 0));
    assert!(ok, "unexpected last line {last:?}");
    if let (false, Some(keep)) = (cpp, std::env::var_os("KDRAY_C_TEST_OUT")) {
        std::fs::copy(&exe, &keep)
            .unwrap_or_else(|e| panic!("cannot copy the C test program to {keep:?}: {e}"));
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn c_test_program_passes() {
    build_and_run_test_program(false);
}

#[test]
fn c_test_program_passes_as_cpp17() {
    build_and_run_test_program(true);
}

fn compile_header_alone(cpp: bool) {
    let out = out_dir(if cpp { "hpp" } else { "h" });
    let cc = compiler(cpp, &out);
    let src = out.join(if cpp { "header.cpp" } else { "header.c" });
    std::fs::write(&src, "#include \"kdray.h\"\n").unwrap();
    let mut cmd = cc.to_command();
    cmd.arg(if cpp { "-std=c++17" } else { "-std=c99" })
        .args(STRICT)
        .arg("-fsyntax-only")
        .arg("-I")
        .arg(root().join("include"))
        .arg(&src);
    run(
        cmd,
        if cpp {
            "include/kdray.h as C++17"
        } else {
            "include/kdray.h as C99"
        },
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn header_compiles_as_c99() {
    compile_header_alone(false);
}

#[test]
fn header_compiles_as_cpp17() {
    compile_header_alone(true);
}

/// Keeps the dependency on the library explicit, so cargo builds (and links) it for this test.
#[test]
fn linked_library_is_this_version() {
    // SAFETY: a static NUL-terminated string.
    let v = unsafe { std::ffi::CStr::from_ptr(kdray::ffi::kdr_version_string()) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

/// The README shows `examples/minimal.c`, `examples/all_hits.c` and `examples/masks.rs` as they
/// are: the first code block after the line that names each file is the file, byte for byte, so
/// the listing a reader copies is the one compiled (and run) by the tests.
#[test]
fn readme_shows_the_examples_verbatim() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    for (name, lang) in [
        ("examples/minimal.c", "c"),
        ("examples/all_hits.c", "c"),
        ("examples/instances.c", "c"),
        ("examples/masks.rs", "rust"),
        ("examples/instances.rs", "rust"),
    ] {
        let file = std::fs::read_to_string(root().join(name)).unwrap();
        let mention = format!("(`{name}`");
        let after = readme
            .find(&mention)
            .unwrap_or_else(|| panic!("README.md no longer introduces {name} as {mention}..."));
        let block = readme[after..]
            .split_once(&format!("```{lang}\n"))
            .and_then(|(_, rest)| rest.split_once("```\n"))
            .map(|(block, _)| block)
            .unwrap_or_else(|| panic!("no ```{lang} block after the mention of {name}"));
        assert!(
            block == file,
            "README.md's listing of {name} differs from the file; paste the file into the \
             README:\n--- README.md\n{block}--- {name}\n{file}"
        );
    }
}

/// `examples/all_hits.c` (also shown in the README): a filter that rejects every hit sees every
/// triangle along the ray, and a mask hides a mesh.
#[test]
fn all_hits_example_runs() {
    let out = out_dir("all_hits");
    let cc = compiler(false, &out);
    let exe = out.join("all_hits");
    let mut cmd = cc.to_command();
    cmd.arg("-std=c99")
        .args(STRICT)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("examples/all_hits.c"))
        .arg("-o")
        .arg(&exe)
        .arg(staticlib())
        .args(["-lpthread", "-ldl", "-lm"]);
    run(cmd, "compiling examples/all_hits.c");
    let text = run(Command::new(&exe), "running examples/all_hits.c");
    let hits = text.split_once(':').map(|(_, r)| r).unwrap_or("");
    assert!(text.starts_with("closest: none;"), "{text}");
    assert!(
        hits.contains("mesh 0 at t=1") && hits.contains("mesh 2 at t=3"),
        "{text}"
    );
    assert!(!hits.contains("mesh 1"), "{text}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `examples/instances.c` (also shown in the README): three instances, each hit where it is.
#[test]
fn instances_example_runs() {
    let out = out_dir("instances");
    let cc = compiler(false, &out);
    let exe = out.join("instances");
    let mut cmd = cc.to_command();
    cmd.arg("-std=c99")
        .args(STRICT)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("examples/instances.c"))
        .arg("-o")
        .arg(&exe)
        .arg(staticlib())
        .args(["-lpthread", "-ldl", "-lm"]);
    run(cmd, "compiling examples/instances.c");
    let text = run(Command::new(&exe), "running examples/instances.c");
    assert_eq!(
        text,
        "instance 0: mesh 0 triangle 0 at t=5\ninstance 1: mesh 0 triangle 0 at t=5\n\
         instance 2: mesh 0 triangle 0 at t=5\n"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The README's minimal C program builds with the strict flags and finds its hit.
#[test]
fn readme_minimal_example_runs() {
    let out = out_dir("minimal");
    let cc = compiler(false, &out);
    let exe = out.join("minimal");
    let mut cmd = cc.to_command();
    cmd.arg("-std=c99")
        .args(STRICT)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("examples/minimal.c"))
        .arg("-o")
        .arg(&exe)
        .arg(staticlib())
        .args(["-lpthread", "-ldl", "-lm"]);
    run(cmd, "compiling examples/minimal.c");
    let text = run(Command::new(&exe), "running examples/minimal.c");
    assert!(text.starts_with("hit mesh 0 triangle 0 at t=1 "), "{text}");
    let _ = std::fs::remove_dir_all(&out);
}
