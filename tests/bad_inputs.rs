//! The bad-input catalogue, beyond what tests/contract.rs already asserts: for each argument
//! of each function, the values a careless or hostile caller passes (huge and overflowing counts,
//! misaligned pointers, huge strides, indices at and past the end, odd paths, extreme option
//! values, out-of-range lane flags), through the C ABI and the safe API. Each case asserts the
//! status, the message (function name first, then the argument at fault) and that nothing
//! changed: no mesh added, a built scene still built with the same hits, out-pointers untouched.

mod common;
use common::*;
use kdray::ffi::*;
use kdray::{BuildOptions, ErrorKind, Hit, Mesh, Ray, RayPacket16, Scene};
use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};

use KdrStatus::*;

fn message() -> String {
    // SAFETY: never NULL, NUL-terminated, valid until the next call on this thread.
    unsafe { CStr::from_ptr(kdr_last_error_message()) }
        .to_string_lossy()
        .into_owned()
}

#[track_caller]
fn assert_err(st: KdrStatus, want: KdrStatus, function: &str, words: &[&str]) {
    let m = message();
    assert_eq!(st, want, "message: {m}");
    assert!(m.starts_with(&format!("{function}: ")), "{m:?}");
    for w in words {
        assert!(m.contains(w), "{m:?} does not say {w:?}");
    }
}

const QUAD_V: [f32; 12] = [0., 0., 0., 1., 0., 0., 1., 1., 0., 0., 1., 0.];
const QUAD_I: [u32; 6] = [0, 1, 2, 0, 2, 3];

/// A built scene holding the unit quad as mesh 0.
struct Quad(*mut KdrScene);

impl Quad {
    fn new() -> Quad {
        let mut p = null_mut();
        // SAFETY: a valid out-pointer.
        assert_eq!(unsafe { kdr_scene_create(&mut p) }, KDR_OK);
        let q = Quad(p);
        let mut id = 9;
        // SAFETY: live scene; the quad's 4 packed vertices and 2 triangles.
        let st = unsafe {
            kdr_scene_add_triangles(p, QUAD_V.as_ptr(), 4, 12, QUAD_I.as_ptr(), 2, &mut id)
        };
        assert_eq!((st, id), (KDR_OK, 0));
        // SAFETY: live scene, default options.
        assert_eq!(unsafe { kdr_scene_build(p, null()) }, KDR_OK);
        q
    }

    /// The scene is as `new` left it: built, 2 triangles, and the quad is hit where it is.
    #[track_caller]
    fn assert_unchanged(&self) {
        let mut info = KdrSceneInfo::default();
        // SAFETY: live scene, valid out-pointer.
        assert_eq!(unsafe { kdr_scene_get_info(self.0, &mut info) }, KDR_OK);
        assert_eq!(info.triangles, 2, "a mesh was (half) added");
        let mut h = Hit::MISS;
        let r = Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, 1.0]);
        // SAFETY: live scene, valid ray and hit.
        assert_eq!(unsafe { kdr_intersect1(self.0, &r, &mut h, 0) }, KDR_OK);
        assert_eq!((h.geom_id, h.prim_id, h.t), (0, 0, 1.0));
    }

    /// `kdr_scene_add_triangles` on this scene; the id must be untouched on failure.
    ///
    /// # Safety
    /// As `kdr_scene_add_triangles`, for the arguments given.
    unsafe fn add(
        &self,
        v: *const f32,
        vc: usize,
        stride: usize,
        i: *const u32,
        tc: usize,
    ) -> KdrStatus {
        // SAFETY: the caller's.
        unsafe { self.add_with(kdr_scene_add_triangles, v, vc, stride, i, tc) }
    }

    /// As [`Quad::add`], through `add` (`kdr_scene_add_triangles` or
    /// `kdr_scene_add_shared_triangles`).
    ///
    /// # Safety
    /// As `add`, for the arguments given.
    unsafe fn add_with(
        &self,
        add: AddFn,
        v: *const f32,
        vc: usize,
        stride: usize,
        i: *const u32,
        tc: usize,
    ) -> KdrStatus {
        let mut id = 777;
        // SAFETY: the caller's.
        let st = unsafe { add(self.0, v, vc, stride, i, tc, &mut id) };
        if st != KDR_OK {
            assert_eq!(id, 777, "a failed call wrote out_geom_id");
        }
        st
    }
}

impl Drop for Quad {
    fn drop(&mut self) {
        // SAFETY: created by kdr_scene_create, destroyed once.
        unsafe { kdr_scene_destroy(self.0) };
    }
}

/// A call that adds a mesh from strided vertices and indices.
type AddFn = unsafe extern "C" fn(
    *mut KdrScene,
    *const f32,
    usize,
    usize,
    *const u32,
    usize,
    *mut u32,
) -> KdrStatus;

/// The two, which take and check the same arguments: the copying call and the shared-buffer one.
const ADDS: [(AddFn, &str); 2] = [
    (kdr_scene_add_triangles, "kdr_scene_add_triangles"),
    (
        kdr_scene_add_shared_triangles,
        "kdr_scene_add_shared_triangles",
    ),
];

#[test]
fn add_triangles_counts_that_overflow_or_lack_their_buffer() {
    for (f, name) in ADDS {
        let q = Quad::new();
        let (v, i) = (QUAD_V.as_ptr(), QUAD_I.as_ptr());
        // SAFETY (every call below): each is refused before anything is read, or reads only the quad.
        unsafe {
            // (vertex_count - 1) * stride + 12 overflows.
            let st = q.add_with(f, v, usize::MAX, 12, i, 2);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["vertex_count", "overflows"],
            );
            // Two vertices a huge stride apart: the second lies past the address space.
            let st = q.add_with(f, v, 2, usize::MAX & !3, i, 0);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["vertices", "address space"],
            );
            // 3 * triangle_count overflows.
            let st = q.add_with(f, v, 4, 12, i, usize::MAX);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["triangle_count", "overflows"],
            );
            let st = q.add_with(f, v, 4, 12, i, usize::MAX / 3 + 1);
            assert_err(st, KDR_ERROR_INVALID_ARGUMENT, name, &["triangle_count"]);
            // Counts that fit usize but not the address space, for either array.
            let st = q.add_with(f, v, usize::MAX / 8, 4096, i, 2);
            assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT, "{}", message());
            let st = q.add_with(f, v, isize::MAX as usize / 4, 12, i, 2);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["vertices", "address space"],
            );
            let st = q.add_with(f, v, 4, 12, i, isize::MAX as usize / 8);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["indices", "address space"],
            );
            // A count with a NULL buffer, at every size.
            for n in [1, 4, 1 << 40] {
                let st = q.add_with(f, null(), n, 12, i, 0);
                assert_err(st, KDR_ERROR_NULL_POINTER, name, &["vertices is NULL"]);
                let st = q.add_with(f, v, 4, 12, null(), n);
                assert_err(st, KDR_ERROR_NULL_POINTER, name, &["indices is NULL"]);
            }
        }
        q.assert_unchanged();
    }
}

#[test]
fn add_triangles_misaligned_buffers_and_huge_strides() {
    for (f, name) in ADDS {
        let q = Quad::new();
        let bytes = [0u8; 64];
        // One byte past a 4-aligned address: never a valid `float *` / `uint32_t *`.
        let odd = bytes
            .as_ptr()
            .wrapping_add(1 + bytes.as_ptr().align_offset(4));
        // SAFETY: misaligned pointers are refused before they are read.
        unsafe {
            let st = q.add_with(f, odd.cast(), 1, 12, QUAD_I.as_ptr(), 0);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["vertices", "not aligned"],
            );
            let st = q.add_with(f, QUAD_V.as_ptr(), 4, 12, odd.cast(), 1);
            assert_err(
                st,
                KDR_ERROR_INVALID_ARGUMENT,
                name,
                &["indices", "not aligned"],
            );
            // Strides 1 to 3 bytes off a multiple of 4 above 12, and far above 12.
            for s in [17, 18, 19, 4097, usize::MAX] {
                let st = q.add_with(f, QUAD_V.as_ptr(), 4, s, QUAD_I.as_ptr(), 2);
                assert_err(st, KDR_ERROR_INVALID_ARGUMENT, name, &["vertex_stride"]);
            }
        }
        q.assert_unchanged();
        // A huge stride is fine for a single vertex: nothing past it is read.
        let p = [1.0f32, 2.0, 3.0];
        // SAFETY: one vertex of 12 bytes; no index.
        assert_eq!(
            unsafe { q.add_with(f, p.as_ptr(), 1, 1 << 40, null(), 0) },
            KDR_OK
        );
    }
}

#[test]
fn add_triangles_indices_at_and_past_the_end() {
    for (f, name) in ADDS {
        let q = Quad::new();
        for (idx, vc, words) in [
            (
                [0u32, 1, 4],
                4,
                "index 4 of triangle 0 is out of range (vertex_count 4)",
            ),
            ([0, u32::MAX, 1], 4, "index 4294967295 of triangle 0"),
            (
                [0, 0, 0],
                0,
                "index 0 of triangle 0 is out of range (vertex_count 0)",
            ),
        ] {
            // SAFETY: `vc` of the quad's vertices (NULL allowed for none); one triangle.
            let st = unsafe {
                let v = if vc == 0 { null() } else { QUAD_V.as_ptr() };
                q.add_with(f, v, vc, 12, idx.as_ptr(), 1)
            };
            assert_err(st, KDR_ERROR_INVALID_GEOMETRY, name, &[words]);
        }
        q.assert_unchanged();
    }
}

/// A fuzz finding (fuzz/regressions/mesh_trace/rebuild_after_failed_add.bin; the harness's
/// expectation was wrong, the library right): a failed add to a built scene leaves it built,
/// and a failed rebuild after it too.
#[test]
fn a_failed_add_then_a_failed_rebuild_leave_a_built_scene_built() {
    let q = Quad::new();
    // SAFETY: refused before the vertices are read.
    let st = unsafe { q.add(QUAD_V.as_ptr(), 4, 13, QUAD_I.as_ptr(), 2) };
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    let mut o = std::mem::MaybeUninit::<KdrBuildOptions>::uninit();
    // SAFETY: init fills every field.
    let mut o = unsafe {
        kdr_build_options_init(o.as_mut_ptr());
        o.assume_init()
    };
    o.axis_aligned_path = 2;
    // SAFETY: live scene, initialised options.
    let st = unsafe { kdr_scene_build(q.0, &o) };
    assert_err(
        st,
        KDR_ERROR_INVALID_ARGUMENT,
        "kdr_scene_build",
        &["axis_aligned_path"],
    );
    q.assert_unchanged();
}

#[test]
fn streams_with_counts_past_the_address_space() {
    let q = Quad::new();
    let r = [Ray::new([0.5, 0.5, -1.0], [0.0, 0.0, 1.0])];
    let mut h = [Hit::MISS];
    let mut o = [9i32];
    for n in [usize::MAX, isize::MAX as usize / 16] {
        // SAFETY: the count is refused before either array is touched.
        let (a, b) = unsafe {
            (
                kdr_intersect_stream(q.0, r.as_ptr(), h.as_mut_ptr(), n, 0),
                kdr_occluded_stream(q.0, r.as_ptr(), o.as_mut_ptr(), n, 0),
            )
        };
        assert_eq!(a, KDR_ERROR_INVALID_ARGUMENT);
        assert_err(
            b,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded_stream",
            &["address space"],
        );
    }
    assert_eq!((h[0], o[0]), (Hit::MISS, 9), "nothing written");
    q.assert_unchanged();
}

#[test]
fn any_nonzero_lane_flag_is_active() {
    let q = Quad::new();
    let mut p = RayPacket16::default();
    for i in 0..16 {
        p.set(i, &Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, 1.0]));
    }
    let valid: [i32; 16] = std::array::from_fn(|i| match i % 4 {
        0 => 0,
        1 => -1,
        2 => i32::MIN,
        _ => 0x100,
    });
    let mut o = [9i32; 16];
    // SAFETY: live scene, 16 lane flags, aligned packet and outputs.
    assert_eq!(
        unsafe { kdr_occluded16(q.0, valid.as_ptr(), &p, o.as_mut_ptr(), 0) },
        KDR_OK
    );
    for (i, &oi) in o.iter().enumerate() {
        assert_eq!(oi, if i % 4 == 0 { 9 } else { 1 }, "lane {i}");
    }
}

#[test]
fn obj_paths_that_are_not_files() {
    let q = Quad::new();
    let dir = std::env::temp_dir();
    let f = "kdr_scene_add_obj";
    for (path, status, words) in [
        (String::new(), KDR_ERROR_IO, vec!["cannot"]),
        (
            dir.display().to_string(),
            KDR_ERROR_IO,
            vec![dir.to_str().unwrap()],
        ),
        (
            dir.join("kdray-no-such-file.obj").display().to_string(),
            KDR_ERROR_IO,
            vec!["kdray-no-such-file.obj"],
        ),
    ] {
        let c = CString::new(path).unwrap();
        let mut id = 777;
        // SAFETY: live scene, NUL-terminated path, valid out-pointer.
        let st = unsafe { kdr_scene_add_obj(q.0, c.as_ptr(), &mut id) };
        assert_err(st, status, f, &words);
        assert_eq!(id, 777);
    }
    // Not UTF-8.
    let bad = c"kdray-\xff\xfe.obj";
    let mut id = 777;
    // SAFETY: as above.
    let st = unsafe { kdr_scene_add_obj(q.0, bad.as_ptr(), &mut id) };
    assert_err(st, KDR_ERROR_INVALID_ARGUMENT, f, &["path", "UTF-8"]);
    assert_eq!(id, 777);
    q.assert_unchanged();
}

#[test]
fn extreme_but_valid_options_build_or_are_refused_never_crash() {
    let q = Quad::new();
    let f = "kdr_scene_build";
    for (k, (tc, ic)) in [
        (f32::MAX, f32::MAX),
        (1e-45, 1.0),  // a denormal traversal cost
        (1.0, 1e-45),  // a denormal intersection cost
        (1e30, 1e-30), // the cost model says "never split"
        (1e-30, 1e30), // ... and "always split"
        (-0.0, 1.0),   // negative zero is not > 0
        (f32::NEG_INFINITY, 1.0),
    ]
    .into_iter()
    .enumerate()
    {
        let mut o = std::mem::MaybeUninit::<KdrBuildOptions>::uninit();
        // SAFETY: init fills every field.
        let mut o = unsafe {
            kdr_build_options_init(o.as_mut_ptr());
            o.assume_init()
        };
        o.traversal_cost = tc;
        o.intersection_cost = ic;
        o.max_depth = [0, 1, 64][k % 3];
        o.max_leaf_size = [0, 1, u32::MAX / 2][k % 3];
        // SAFETY: live scene, initialised options.
        let st = unsafe { kdr_scene_build(q.0, &o) };
        match st {
            KDR_OK => {}
            KDR_ERROR_INVALID_ARGUMENT => assert!(message().starts_with(f), "{}", message()),
            other => panic!("case {k}: {other:?}: {}", message()),
        }
        if tc <= 0.0 {
            assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT, "case {k}");
            assert!(message().contains("traversal_cost"));
        }
        q.assert_unchanged();
    }
}

// The safe API's own checks (the C layer delegates to them, so their messages reach C users).

#[test]
fn mesh_from_strided_refuses_what_it_cannot_read() {
    let v = [0.0f32; 12];
    type Case<'a> = (&'a [f32], usize, usize, &'a [u32], &'a str);
    let cases: [Case; 5] = [
        (&v, 4, 2, &[0, 1, 2], "stride 2 floats is below 3"),
        (
            &v,
            4,
            3,
            &[0, 1, 2, 3],
            "4 indices is not a whole number of triangles",
        ),
        (
            &v,
            5,
            3,
            &[0, 1, 2],
            "vertex buffer holds 12 floats, 5 vertices at stride 3 need 15",
        ),
        (&v, usize::MAX, 3, &[], "overflows"),
        (&v, 2, usize::MAX, &[], "overflows"),
    ];
    for (buf, n, stride, idx, words) in cases {
        let e = Mesh::from_strided(buf, n, stride, idx).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
        assert!(e.message().contains(words), "{e}");
    }
    // A stride of 0 floats too (a C stride of 0 bytes is refused earlier).
    let e = Mesh::from_strided(&v, 1, 0, &[]).unwrap_err();
    assert!(e.message().contains("below 3"), "{e}");
}

#[test]
fn build_options_fields_the_c_struct_lacks() {
    let mut s = common::build(vec![grid(2, 2, 0.0, 1.0)]);
    let before = s.info().unwrap();
    let base = BuildOptions::default();
    let bad: [(&str, BuildOptions); 5] = [
        ("empty_bonus", {
            let mut o = base;
            o.kd.empty_bonus = f32::NAN;
            o
        }),
        ("empty_bonus", {
            let mut o = base;
            o.kd.empty_bonus = 1.0;
            o
        }),
        ("empty_bonus", {
            let mut o = base;
            o.kd.empty_bonus = -0.1;
            o
        }),
        ("max_leaf_size", {
            let mut o = base;
            o.kd.max_leaf_size = 0;
            o
        }),
        ("threads", {
            let mut o = base;
            o.threads = kdray::scene::MAX_BUILD_THREADS + 1;
            o
        }),
    ];
    for (field, o) in bad {
        let e = s.build(&o).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
        assert!(e.message().contains(field), "{e} does not name {field}");
        assert!(s.is_built());
        assert_eq!(s.info().unwrap().nodes, before.nodes);
    }
}

#[test]
fn safe_api_streams_and_states() {
    let rays = [Ray::new([0.1, 0.1, -1.0], [0.0, 0.0, 1.0]); 3];
    let mut s = Scene::new();
    let e = s.intersect1(&rays[0], 0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidState);
    assert!(e.message().contains("call kdr_scene_build"), "{e}");
    assert_eq!(s.info().unwrap_err().kind(), ErrorKind::InvalidState);
    s.add_mesh(grid(2, 2, 0.0, 1.0)).unwrap();
    s.build(&BuildOptions::default()).unwrap();
    let mut hits = [Hit::MISS; 2];
    let e = s.intersect_stream(&rays, &mut hits, 0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert_eq!(e.message(), "3 rays but room for 2 results");
    assert_eq!(hits, [Hit::MISS; 2], "nothing written");
    let mut occ = [false; 4];
    let e = s.occluded_stream(&rays, &mut occ, 0).unwrap_err();
    assert_eq!(e.message(), "3 rays but room for 4 results");
    assert_eq!(occ, [false; 4]);
    let e = s.occluded1(&rays[0], 1 << 31).unwrap_err();
    assert!(e.message().contains("unknown bits 0x80000000"), "{e}");
    let e = s.add_obj("/nonexistent/kdray.obj").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.message().contains("/nonexistent/kdray.obj"), "{e}");
    assert!(s.is_built(), "a failed add leaves the scene built");
    assert_eq!(s.meshes().len(), 1);
}

/// Every way an OBJ file can be wrong, through the C ABI: a readable file with bad content is
/// `KDR_ERROR_PARSE` whose message names the path, the line (and for bytes that are not UTF-8
/// text, the byte offset) and what was expected; a file without a triangle that can be hit is
/// refused the same way whether it is empty or not. Nothing is added on failure.
#[test]
fn obj_content_errors_name_the_line_and_what_was_expected() {
    let dir = std::env::temp_dir().join(format!("kdray-bad-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = Quad::new();
    let f = "kdr_scene_add_obj";
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    // Pseudo-random bytes (a fixed xorshift sequence): binary data, not text.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let noise: Vec<u8> = (0..4096)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 56) as u8
        })
        .collect();
    let first_bad = std::str::from_utf8(&noise).unwrap_err().valid_up_to();
    let noise_line = 1 + noise[..first_bad].iter().filter(|&&b| b == b'\n').count();
    let noise_offset = format!("byte offset {first_bad} ");
    let noise_line = format!("line {noise_line}:");
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "latin1.obj",
            b"v 0 0 0\nv 1 0 0\n# caf\xe9\nv 0 1 0\nf 1 2 3\n".to_vec(),
            vec!["line 3:", "byte offset 21 ", "0xe9", "UTF-8"],
        ),
        (
            "noise.obj",
            noise,
            vec![&noise_line, &noise_offset, "UTF-8"],
        ),
        (
            "two-coordinates.obj",
            b"v 1 0\n".to_vec(),
            vec!["line 1:", "expected 3 numbers (v x y z), got 2", "'v 1 0'"],
        ),
        (
            // The first bad line is named, not the face after it that uses the vertex.
            "first-line-first.obj",
            b"v 1 2\nf 1 2 3\n".to_vec(),
            vec!["line 1:", "expected 3 numbers (v x y z), got 2"],
        ),
        (
            "not-a-number.obj",
            format!("{tri}v abc 0 0\n").into_bytes(),
            vec!["line 4:", "'abc' is not a number", "v x y z"],
        ),
        (
            "weight-zero.obj",
            b"v 0 0 0 0\n".to_vec(),
            vec!["line 1:", "weight w is 0"],
        ),
        (
            "five-numbers.obj",
            b"v 0 0 0\nv 0 0 0 1 1\n".to_vec(),
            vec!["line 2:", "2 numbers after x y z", "colour r g b"],
        ),
        (
            "bad-colour.obj",
            b"v 0 0 0 1 red 1\n".to_vec(),
            vec!["line 1:", "'red' is not a number"],
        ),
        (
            "texcoord.obj",
            format!("{tri}vt 0.5\nf 1 2 3\n").into_bytes(),
            vec!["line 4:", "expected 2 numbers (vt u v), got 1"],
        ),
        (
            "normal.obj",
            format!("{tri}vn 0 0 z\nf 1 2 3\n").into_bytes(),
            vec!["line 4:", "'z' is not a number (vn x y z expected)"],
        ),
        (
            "face-word.obj",
            format!("{tri}f 1 2 x\n").into_bytes(),
            vec![
                "line 4:",
                "'x' in vertex 'x' of a face is not an index",
                "v/vt/vn",
            ],
        ),
        (
            "face-empty.obj",
            format!("{tri}\n\nf\n").into_bytes(),
            vec!["line 6:", "a face ('f') lists no vertices"],
        ),
        (
            "face-four-indices.obj",
            format!("{tri}f 1/1/1/1 2 3\n").into_bytes(),
            vec!["line 4:", "'1/1/1/1'", "more than 3 indices"],
        ),
        (
            "face-no-position.obj",
            format!("{tri}vn 0 0 1\nf //1 2 3\n").into_bytes(),
            vec!["line 5:", "'//1'", "no position index"],
        ),
        (
            // Faces are resolved when `o` or `g` ends their object: a vertex defined after
            // that is out of reach.
            "face-past-object-end.obj",
            format!("{tri}f 1 2 4\no next\nv 0 0 1\n").into_bytes(),
            vec![
                "line 4:",
                "position index 4 is out of range",
                "has 3 positions before line 5, where 'o' ends the object",
            ],
        ),
        (
            "face-past-last.obj",
            format!("{tri}f 1 2 3\nf 1 2 4\n").into_bytes(),
            vec![
                "line 5:",
                "position index 4 is out of range",
                "has 3 positions",
            ],
        ),
        (
            "usemtl.obj",
            format!("{tri}usemtl\nf 1 2 3\n").into_bytes(),
            vec!["line 4:", "'usemtl' names no material"],
        ),
        (
            "colours.obj",
            b"v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(),
            vec![
                "line 4:",
                "vertex 3",
                "only 1 vertices have a colour",
                "line 1",
            ],
        ),
    ];
    for (name, bytes, words) in &cases {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let path = p.to_str().unwrap();
        let c = CString::new(path).unwrap();
        let mut id = 777;
        // SAFETY: live scene, NUL-terminated path, valid out-pointer.
        let st = unsafe { kdr_scene_add_obj(q.0, c.as_ptr(), &mut id) };
        let mut want = vec![path, "is not valid OBJ"];
        want.extend(words);
        assert_err(st, KDR_ERROR_PARSE, f, &want);
        assert_eq!(id, 777, "{name}");
        // The safe API says the same.
        let e = Scene::new().add_obj(&p).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Parse, "{name}: {e}");
        assert_eq!(format!("{f}: {e}"), message_of(&p), "{name}");
    }

    // No triangle to trace: refused alike, empty or not.
    let none: [(&str, &str, &[&str]); 6] = [
        ("empty.obj", "", &["no vertex ('v') or face ('f') records"]),
        (
            "comments.obj",
            "# nothing\n\no name\n",
            &["no vertex ('v') or face ('f') records"],
        ),
        (
            "vertices-only.obj",
            "# three vertices\nv 0 0 0\nv 1 0 0\nv 0 1 0\n",
            &["3 vertices (the first on line 2)", "no face ('f') records"],
        ),
        (
            "collinear.obj",
            "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 3 2 1\n",
            &["its 2 triangles (from 2 face records, the first on line 4) are all degenerate"],
        ),
        (
            "points-and-lines.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nf 3\nf 1 1 1\n",
            &["its 3 triangles (from 3 face records", "degenerate"],
        ),
        (
            "non-finite.obj",
            "v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n",
            &["its 1 triangle (from 1 face record, the first on line 4) is degenerate"],
        ),
    ];
    for (name, text, words) in none {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let path = p.to_str().unwrap();
        let c = CString::new(path).unwrap();
        let mut id = 777;
        // SAFETY: as above.
        let st = unsafe { kdr_scene_add_obj(q.0, c.as_ptr(), &mut id) };
        let mut want = vec![path, "holds no triangle to trace"];
        want.extend(words);
        assert_err(st, KDR_ERROR_PARSE, f, &want);
        assert_eq!(id, 777, "{name}");
    }
    q.assert_unchanged();

    // One degenerate triangle among good ones is kept (in the id space, never hit), as in
    // kdr_scene_add_triangles; so are line records.
    let p = dir.join("mixed.obj");
    std::fs::write(
        &p,
        "v 0 0 5\nv 1 0 5\nv 0 1 5\nv 2 0 5\nf 1 2 4\nl 1 2\nf 1 2 3\n",
    )
    .unwrap();
    let mut s = Scene::new();
    let id = s.add_obj(&p).unwrap();
    assert_eq!(s.meshes()[id as usize].triangle_count(), 3);
    s.build(&BuildOptions::default()).unwrap();
    assert_eq!(s.info().unwrap().invalid_triangles, 2);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The message `kdr_scene_add_obj` leaves for `p` (on a scratch scene).
fn message_of(p: &std::path::Path) -> String {
    let mut s = null_mut();
    // SAFETY: a valid out-pointer.
    assert_eq!(unsafe { kdr_scene_create(&mut s) }, KDR_OK);
    let c = CString::new(p.to_str().unwrap()).unwrap();
    let mut id = 0;
    // SAFETY: live scene, NUL-terminated path, valid out-pointer.
    assert_ne!(unsafe { kdr_scene_add_obj(s, c.as_ptr(), &mut id) }, KDR_OK);
    let m = message();
    // SAFETY: created above, destroyed once.
    unsafe { kdr_scene_destroy(s) };
    m
}

/// The fuzz target's OBJ inputs (fuzz/seeds and fuzz/regressions, split as
/// fuzz/fuzz_targets/obj_loader.rs splits them), and a thousand byte-level mutations of
/// them: a file that was just written is never `KDR_ERROR_IO`, and every `KDR_ERROR_PARSE`
/// names a line (or says the file holds no triangle).
#[test]
fn obj_mutations_are_parse_errors_that_name_a_line() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut inputs = Vec::new();
    for d in ["seeds/obj_loader", "regressions/obj_loader"] {
        for e in std::fs::read_dir(root.join(d)).unwrap() {
            let data = std::fs::read(e.unwrap().path()).unwrap();
            inputs.push(data[..data.len().saturating_sub(64)].to_vec());
        }
    }
    assert!(
        inputs.len() >= 4,
        "fuzz inputs not found under {}",
        root.display()
    );
    let p = std::env::temp_dir().join(format!("kdray-obj-mutant-{}.obj", std::process::id()));
    let c = CString::new(p.to_str().unwrap()).unwrap();
    let q = Quad::new();
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut tally = [0usize; 2];
    for round in 0..1000 {
        let mut data = inputs[round % inputs.len()].clone();
        for _ in 0..1 + next() % 4 {
            let r = next();
            let at = (r >> 8) as usize % (data.len() + 1);
            let byte = b"0123456789 -./\nvftl#\xff\xc3e+"[(r % 24) as usize];
            match r % 3 {
                0 if at < data.len() => data[at] = byte,
                1 => data.insert(at, byte),
                _ if at < data.len() => {
                    data.remove(at);
                }
                _ => {}
            }
        }
        std::fs::write(&p, &data).unwrap();
        let mut id = 777;
        // SAFETY: live scene, NUL-terminated path, valid out-pointer.
        let st = unsafe { kdr_scene_add_obj(q.0, c.as_ptr(), &mut id) };
        let m = message();
        let text = String::from_utf8_lossy(&data);
        match st {
            KDR_OK => tally[0] += 1,
            KDR_ERROR_PARSE => {
                tally[1] += 1;
                assert!(
                    m.contains(": line ") || m.contains("holds no triangle"),
                    "names no line: {m}\n--- input:\n{text}"
                );
                assert_eq!(id, 777);
            }
            other => panic!("{other:?}: {m}\n--- input:\n{text}"),
        }
    }
    let _ = std::fs::remove_file(&p);
    println!("{} loaded, {} parse errors", tally[0], tally[1]);
    assert!(tally[0] > 20 && tally[1] > 100, "{tally:?}");
}

/// Masks, filters and the `_args` trace calls: unknown meshes, NULL scenes and callbacks,
/// unknown flags in the arguments, and a filter that tries to change the scene it is called
/// from. Each refused with its status and a message naming the function and the argument;
/// nothing changes.
#[test]
fn masks_filters_and_trace_arguments() {
    use kdray::{Candidate, TraceArgs};
    use std::ffi::c_void;
    let q = Quad::new();
    let r = Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, 1.0]);
    let mut h = Hit::MISS;
    let mut occ = 7;
    // SAFETY (every call below): live scene or NULL, valid or NULL pointers as each case says.
    unsafe {
        let m = "kdr_scene_set_mesh_mask";
        assert_err(
            kdr_scene_set_mesh_mask(null_mut(), 0, 1),
            KDR_ERROR_NULL_POINTER,
            m,
            &["scene"],
        );
        for id in [1, 7, u32::MAX] {
            let st = kdr_scene_set_mesh_mask(q.0, id, 1);
            assert_err(st, KDR_ERROR_INVALID_ARGUMENT, m, &["geom_id", "has 1"]);
        }
        extern "C" fn reject(_: *mut c_void, _: *const Candidate) -> i32 {
            0
        }
        let f = "kdr_scene_set_mesh_filter";
        let user = 5usize as *mut c_void;
        let st = kdr_scene_set_mesh_filter(null_mut(), 0, Some(reject), null_mut());
        assert_err(st, KDR_ERROR_NULL_POINTER, f, &["scene"]);
        let st = kdr_scene_set_mesh_filter(q.0, 0, None, user);
        assert_err(st, KDR_ERROR_NULL_POINTER, f, &["filter is NULL", "user"]);
        let st = kdr_scene_set_mesh_filter(q.0, 3, Some(reject), null_mut());
        assert_err(st, KDR_ERROR_INVALID_ARGUMENT, f, &["geom_id 3"]);
        // Removing a filter that is not there is fine.
        assert_eq!(kdr_scene_set_mesh_filter(q.0, 0, None, null_mut()), KDR_OK);
        q.assert_unchanged();

        let bad = TraceArgs {
            flags: 0x40,
            mask: !0,
        };
        let st = kdr_intersect1_args(q.0, &r, &mut h, &bad);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect1_args",
            &["flags 0x40"],
        );
        let st = kdr_occluded1_args(q.0, &r, &mut occ, &bad);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded1_args",
            &["flags"],
        );
        assert_eq!(occ, 7);
        let st = kdr_intersect1_args(null(), &r, &mut h, null());
        assert_err(
            st,
            KDR_ERROR_NULL_POINTER,
            "kdr_intersect1_args",
            &["scene"],
        );
        let st = kdr_intersect1_args(q.0, null(), &mut h, null());
        assert_err(st, KDR_ERROR_NULL_POINTER, "kdr_intersect1_args", &["ray"]);
        let st = kdr_occluded1_args(q.0, &r, null_mut(), null());
        assert_err(
            st,
            KDR_ERROR_NULL_POINTER,
            "kdr_occluded1_args",
            &["occluded"],
        );
        let (p, valid) = RayPacket16::from_rays(&[r]);
        let valid = valid.map(|v| v as i32);
        let mut hp = kdray::HitPacket16::default();
        let st = kdr_intersect16_args(q.0, valid.as_ptr(), &p, &mut hp, &bad);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect16_args",
            &["flags"],
        );
        let st = kdr_occluded16_args(q.0, null(), &p, [0; 16].as_mut_ptr(), null());
        assert_err(
            st,
            KDR_ERROR_NULL_POINTER,
            "kdr_occluded16_args",
            &["valid"],
        );
        let mut hs = [Hit::MISS; 2];
        let st = kdr_intersect_stream_args(q.0, [r, r].as_ptr(), hs.as_mut_ptr(), 2, &bad);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect_stream_args",
            &["flags"],
        );
        let st = kdr_occluded_stream_args(q.0, null(), [0; 2].as_mut_ptr(), 2, null());
        assert_err(
            st,
            KDR_ERROR_NULL_POINTER,
            "kdr_occluded_stream_args",
            &["rays"],
        );
        q.assert_unchanged();
    }
}

/// A C filter may trace the scene it is called from, and every call that would change a scene
/// is refused from inside it (the trace holds the scene shared): the scene is unchanged after.
#[test]
fn a_filter_cannot_change_a_scene() {
    use kdray::Candidate;
    use std::ffi::c_void;
    struct Tries {
        scene: *mut KdrScene,
        statuses: Vec<KdrStatus>,
        messages: Vec<String>,
    }
    extern "C" fn meddle(user: *mut c_void, _: *const Candidate) -> i32 {
        // SAFETY: the test passes a live `Tries` and traces on this thread only.
        let t = unsafe { &mut *(user as *mut Tries) };
        let s = t.scene;
        let mut id = 0;
        let mut calls = Vec::new();
        // SAFETY: a live scene, valid arguments: each would change the scene outside a filter.
        unsafe {
            calls.push(kdr_scene_add_triangles(
                s,
                QUAD_V.as_ptr(),
                4,
                12,
                QUAD_I.as_ptr(),
                2,
                &mut id,
            ));
            t.messages.push(message());
            calls.push(kdr_scene_add_shared_triangles(
                s,
                QUAD_V.as_ptr(),
                4,
                12,
                QUAD_I.as_ptr(),
                2,
                &mut id,
            ));
            calls.push(kdr_scene_update_vertices(s, 0, QUAD_V.as_ptr(), 4, 12));
            calls.push(kdr_scene_build(s, null()));
            calls.push(kdr_scene_set_mesh_mask(s, 0, 0));
            calls.push(kdr_scene_set_mesh_filter(s, 0, None, null_mut()));
            kdr_scene_destroy(s);
            t.messages.push(message());
            // Tracing is allowed (this ray misses the quad, so it calls no filter).
            let mut h = Hit::MISS;
            let r = Ray::new([5.0, 5.0, -1.0], [0.0, 0.0, 1.0]);
            calls.push(kdr_intersect1(s, &r, &mut h, 0));
        }
        t.statuses.extend(calls);
        1
    }
    let q = Quad::new();
    let mut tries = Tries {
        scene: q.0,
        statuses: Vec::new(),
        messages: Vec::new(),
    };
    let user = &mut tries as *mut Tries as *mut c_void;
    // SAFETY: live scene; the filter and its user outlive every trace below.
    unsafe {
        assert_eq!(
            kdr_scene_set_mesh_filter(q.0, 0, Some(meddle), user),
            KDR_OK
        );
        let mut h = Hit::MISS;
        let r = Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, 1.0]);
        assert_eq!(kdr_intersect1(q.0, &r, &mut h, 0), KDR_OK);
        assert_eq!((h.geom_id, h.prim_id), (0, 0));
        assert_eq!(kdr_scene_set_mesh_filter(q.0, 0, None, null_mut()), KDR_OK);
    }
    let state = KDR_ERROR_INVALID_STATE;
    assert_eq!(tries.statuses[..6], [state; 6], "{:?}", tries.messages);
    assert_eq!(tries.statuses[6], KDR_OK, "tracing from a filter");
    assert!(
        tries.messages[0].contains("intersection filter"),
        "{:?}",
        tries.messages
    );
    assert!(tries.messages[1].starts_with("kdr_scene_destroy: called from an intersection filter"));
    q.assert_unchanged();
}
