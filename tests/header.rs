//! The committed `include/kdray.h` is exactly what cbindgen makes of the source, and carries the
//! crate's version. `KDRAY_BLESS=1 cargo test --test header` rewrites it.

use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn generate() -> String {
    let config = cbindgen::Config::from_file(root().join("cbindgen.toml")).expect("cbindgen.toml");
    // Only the C boundary and the ray/hit types it passes through: the rest of the crate's public
    // constants are not part of the C API (and parsing the files directly needs no cargo
    // metadata).
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(root().join("src/ffi/mod.rs"))
        .with_src(root().join("src/ray.rs"))
        .generate()
        .expect("cbindgen failed")
        .write(&mut out);
    String::from_utf8(out).expect("header is UTF-8")
}

fn header_path() -> PathBuf {
    root().join("include/kdray.h")
}

#[test]
fn committed_header_is_generated() {
    let fresh = generate();
    if std::env::var_os("KDRAY_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(header_path(), &fresh).expect("write include/kdray.h");
        return;
    }
    let committed = std::fs::read_to_string(header_path()).unwrap_or_default();
    if committed != fresh {
        let line = committed
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .map_or(committed.lines().count().min(fresh.lines().count()), |i| i);
        panic!(
            "include/kdray.h is out of date (first difference at line {}); \
             regenerate with `KDRAY_BLESS=1 cargo test --test header`",
            line + 1
        );
    }
}

fn define(header: &str, name: &str) -> String {
    let prefix = format!("#define {name} ");
    header
        .lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .unwrap_or_else(|| panic!("{name} not defined in include/kdray.h"))
        .trim()
        .to_string()
}

#[test]
fn header_version_is_the_crate_version() {
    let h = std::fs::read_to_string(header_path()).expect("include/kdray.h");
    let num = |name: &str| -> u32 {
        define(&h, name)
            .trim_end_matches('u')
            .parse()
            .unwrap_or_else(|_| panic!("{name} is not a number"))
    };
    let cargo = |v: &str| -> u32 { v.parse().unwrap() };
    assert_eq!(
        num("KDR_VERSION_MAJOR"),
        cargo(env!("CARGO_PKG_VERSION_MAJOR"))
    );
    assert_eq!(
        num("KDR_VERSION_MINOR"),
        cargo(env!("CARGO_PKG_VERSION_MINOR"))
    );
    assert_eq!(
        num("KDR_VERSION_PATCH"),
        cargo(env!("CARGO_PKG_VERSION_PATCH"))
    );
    assert_eq!(
        kdray::ffi::KDR_VERSION_MAJOR,
        cargo(env!("CARGO_PKG_VERSION_MAJOR"))
    );
    assert_eq!(
        kdray::ffi::KDR_VERSION_MINOR,
        cargo(env!("CARGO_PKG_VERSION_MINOR"))
    );
    assert_eq!(
        kdray::ffi::KDR_VERSION_PATCH,
        cargo(env!("CARGO_PKG_VERSION_PATCH"))
    );
    // SAFETY: a static NUL-terminated string.
    let s = unsafe { std::ffi::CStr::from_ptr(kdray::ffi::kdr_version_string()) };
    assert_eq!(s.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn header_has_the_contract_names() {
    let h = std::fs::read_to_string(header_path()).expect("include/kdray.h");
    assert_eq!(define(&h, "KDR_INVALID_ID"), "4294967295u");
    assert_eq!(define(&h, "KDR_TRACE_DEFAULT"), "0u");
    assert_eq!(define(&h, "KDR_TRACE_NO_MAILBOX"), "1u");
    assert_eq!(define(&h, "KDR_TRACE_MAILBOX"), "2u");
    for name in [
        "typedef enum KdrStatus {",
        "KDR_OK = 0,",
        "KDR_ERROR_NULL_POINTER = 1,",
        "KDR_ERROR_INVALID_ARGUMENT = 2,",
        "KDR_ERROR_INVALID_GEOMETRY = 3,",
        "KDR_ERROR_INVALID_STATE = 4,",
        "KDR_ERROR_OUT_OF_MEMORY = 5,",
        "KDR_ERROR_IO = 6,",
        "KDR_ERROR_PARSE = 7,",
        "KDR_ERROR_INTERNAL = 8,",
        "typedef enum KdrIntersector {",
        "KDR_INTERSECTOR_TRIACCEL_PLUECKER = 0,",
        "KDR_INTERSECTOR_WATERTIGHT = 1,",
        "KDR_INTERSECTOR_MOLLER_TRUMBORE = 2,",
        "KDR_INTERSECTOR_TRIACCEL_PROJECTION = 3,",
        "typedef struct KdrScene KdrScene;",
        "enum KdrIntersector intersector;",
        "void (*progress)(void *user, float fraction);",
        "const char *kdr_version_string(void);",
        "const char *kdr_last_error_message(void);",
        "const char *kdr_isa_name(void);",
        "enum KdrStatus kdr_build_options_init_sized(struct KdrBuildOptions *options, size_t size);",
        "static inline KdrStatus kdr_build_options_init(KdrBuildOptions *options) {",
        "enum KdrStatus kdr_scene_create(struct KdrScene **out_scene);",
        "void kdr_scene_destroy(struct KdrScene *scene);",
        "enum KdrStatus kdr_scene_build(struct KdrScene *scene, const struct KdrBuildOptions *options);",
        "enum KdrStatus kdr_scene_get_info_sized(const struct KdrScene *scene,",
        "static inline KdrStatus kdr_scene_get_info(const KdrScene *scene, KdrSceneInfo *out_info) {",
    ] {
        assert!(h.contains(name), "include/kdray.h lacks `{name}`");
    }
}
