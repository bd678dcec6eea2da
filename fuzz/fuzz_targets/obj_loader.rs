//! The OBJ loader on arbitrary bytes (written to a file, as `kdr_scene_add_obj` reads a path),
//! then, if it loaded, a build and a few traced rays. The last 64 bytes drive the build options
//! and the rays; the rest is the file.
#![no_main]

#[path = "common.rs"]
mod common;
use common::*;
use kdray::ffi::*;
use libfuzzer_sys::fuzz_target;
use std::ffi::CString;

fuzz_target!(|data: &[u8]| {
    let split = data.len().saturating_sub(64);
    let (file, tail) = data.split_at(split);
    let path = std::env::temp_dir().join(format!("kdray-fuzz-obj-{}.obj", std::process::id()));
    std::fs::write(&path, file).unwrap();
    let cpath = CString::new(path.to_str().unwrap()).unwrap();
    let s = Scene::new();
    let mut id = 77;
    // SAFETY: live scene, NUL-terminated path, valid out-pointer.
    let st = no_internal(unsafe { kdr_scene_add_obj(s.0, cpath.as_ptr(), &mut id) });
    let mut b = Bytes(tail);
    // SAFETY: never NULL, NUL-terminated, valid until the next call on this thread.
    let message = unsafe { std::ffi::CStr::from_ptr(kdr_last_error_message()) }
        .to_string_lossy()
        .into_owned();
    match st {
        KdrStatus::KDR_OK => assert_eq!(id, 0),
        // The file was just written: it can be read, so whatever is wrong is its content, and
        // the message says where (or that it holds no triangle at all).
        KdrStatus::KDR_ERROR_PARSE => {
            assert_eq!(id, 77, "failed call wrote its out-pointer");
            assert!(
                message.contains(": line ") || message.contains("holds no triangle"),
                "a parse error that names no line: {message}"
            );
        }
        KdrStatus::KDR_ERROR_INVALID_GEOMETRY | KdrStatus::KDR_ERROR_OUT_OF_MEMORY => {
            assert_eq!(id, 77, "failed call wrote its out-pointer")
        }
        other => panic!("unexpected status {other:?} from kdr_scene_add_obj: {message}"),
    }
    let built = build(&s, &mut b) == KdrStatus::KDR_OK;
    trace(&s, &mut b, built);
});
