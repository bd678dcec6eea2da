//! The C contract (`docs/c-api.md`), rule by rule, through the `extern "C"` functions
//! themselves. Pointers here are valid unless a test says otherwise: each unsafe call passes live
//! scenes, in-bounds buffers, or NULL on purpose.

// Lanes are indexed across several packets and arrays at once.
#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use kdray::ffi::*;
use kdray::{BuildOptions, Hit, HitPacket16, Ray, RayPacket16};
use std::ffi::{CStr, CString, c_void};
use std::ptr::{null, null_mut};

use KdrStatus::*;

fn message() -> String {
    // SAFETY: never NULL, NUL-terminated, valid until the next call on this thread.
    unsafe { CStr::from_ptr(kdr_last_error_message()) }
        .to_str()
        .unwrap()
        .to_string()
}

/// The status, and the message names `function` first and then `word`.
#[track_caller]
fn assert_err(st: KdrStatus, want: KdrStatus, function: &str, word: &str) {
    let m = message();
    assert_eq!(st, want, "message: {m}");
    assert!(
        m.starts_with(&format!("{function}: ")),
        "{m:?} lacks the function name"
    );
    assert!(m.contains(word), "{m:?} does not name {word:?}");
}

#[track_caller]
fn assert_ok(st: KdrStatus) {
    let m = message();
    assert_eq!(st, KDR_OK, "message: {m}");
    assert_eq!(m, "", "message after success");
}

/// An owned scene handle.
struct S(*mut KdrScene);

impl S {
    fn new() -> S {
        let mut p = null_mut();
        // SAFETY: a valid out-pointer.
        assert_ok(unsafe { kdr_scene_create(&mut p) });
        S(p)
    }
    fn add(&self, v: &[f32], stride_bytes: usize, idx: &[u32]) -> (KdrStatus, u32) {
        let mut id = 777;
        let n = if v.is_empty() {
            0
        } else {
            (v.len() - 3) * 4 / stride_bytes + 1
        };
        // SAFETY: `v` holds `n` vertices at that stride, `idx` whole triangles.
        let st = unsafe {
            kdr_scene_add_triangles(
                self.0,
                v.as_ptr(),
                n,
                stride_bytes,
                idx.as_ptr(),
                idx.len() / 3,
                &mut id,
            )
        };
        (st, id)
    }
    fn add_mesh(&self, m: &kdray::Mesh) -> u32 {
        let (st, id) = self.add(
            m.vertices().unwrap().as_flattened(),
            12,
            m.triangles().unwrap().as_flattened(),
        );
        assert_ok(st);
        id
    }
    fn build(&self) -> KdrStatus {
        // SAFETY: live scene; NULL options = defaults.
        unsafe { kdr_scene_build(self.0, null()) }
    }
    fn build_with(&self, o: &KdrBuildOptions) -> KdrStatus {
        // SAFETY: live scene and options.
        unsafe { kdr_scene_build(self.0, o) }
    }
    fn info(&self) -> (KdrStatus, KdrSceneInfo) {
        let mut i = KdrSceneInfo {
            triangles: 4242,
            ..Default::default()
        };
        // SAFETY: live scene, valid out-pointer.
        let st = unsafe { kdr_scene_get_info(self.0, &mut i) };
        (st, i)
    }
    fn hit(&self, r: &Ray, flags: u32) -> (KdrStatus, Hit) {
        let mut h = sentinel_hit();
        // SAFETY: live scene, valid ray and hit.
        let st = unsafe { kdr_intersect1(self.0, r, &mut h, flags) };
        (st, h)
    }
    fn occ(&self, r: &Ray, flags: u32) -> (KdrStatus, i32) {
        let mut o = 5;
        // SAFETY: live scene, valid ray and out-pointer.
        let st = unsafe { kdr_occluded1(self.0, r, &mut o, flags) };
        (st, o)
    }
    fn hits16(
        &self,
        valid: &[i32; 16],
        rays: &RayPacket16,
        flags: u32,
    ) -> (KdrStatus, HitPacket16) {
        let mut h = sentinel_packet();
        // SAFETY: live scene, 16 valid flags, aligned packets.
        let st = unsafe { kdr_intersect16(self.0, valid.as_ptr(), rays, &mut h, flags) };
        (st, h)
    }
    fn occ16(&self, valid: &[i32; 16], rays: &RayPacket16, flags: u32) -> (KdrStatus, [i32; 16]) {
        let mut o = [9; 16];
        // SAFETY: as for `hits16`.
        let st = unsafe { kdr_occluded16(self.0, valid.as_ptr(), rays, o.as_mut_ptr(), flags) };
        (st, o)
    }
    fn stream(&self, rays: &[Ray], flags: u32) -> (KdrStatus, Vec<Hit>) {
        let mut h = vec![sentinel_hit(); rays.len()];
        // SAFETY: both arrays hold `rays.len()` elements.
        let st = unsafe {
            kdr_intersect_stream(self.0, rays.as_ptr(), h.as_mut_ptr(), rays.len(), flags)
        };
        (st, h)
    }
    fn occ_stream(&self, rays: &[Ray], flags: u32) -> (KdrStatus, Vec<i32>) {
        let mut o = vec![9; rays.len()];
        // SAFETY: both arrays hold `rays.len()` elements.
        let st = unsafe {
            kdr_occluded_stream(self.0, rays.as_ptr(), o.as_mut_ptr(), rays.len(), flags)
        };
        (st, o)
    }
}

impl Drop for S {
    fn drop(&mut self) {
        // SAFETY: made by kdr_scene_create, destroyed once.
        unsafe { kdr_scene_destroy(self.0) }
    }
}

fn sentinel_hit() -> Hit {
    Hit {
        t: -7.0,
        u: -7.0,
        v: -7.0,
        ng: [-7.0; 3],
        prim_id: 12345,
        geom_id: 54321,
        inst_id: 54321,
    }
}

fn sentinel_packet() -> HitPacket16 {
    HitPacket16 {
        t: [-7.0; 16],
        u: [-7.0; 16],
        v: [-7.0; 16],
        ng_x: [-7.0; 16],
        ng_y: [-7.0; 16],
        ng_z: [-7.0; 16],
        prim_id: [12345; 16],
        geom_id: [54321; 16],
        inst_id: [54321; 16],
    }
}

fn options() -> KdrBuildOptions {
    let mut o = std::mem::MaybeUninit::<KdrBuildOptions>::uninit();
    // SAFETY: writable for one struct; init fills every field.
    unsafe {
        kdr_build_options_init(o.as_mut_ptr());
        o.assume_init()
    }
}

/// The unit quad in z = 0: triangles (0,1,2) and (0,2,3).
const QUAD_V: [f32; 12] = [0., 0., 0., 1., 0., 0., 1., 1., 0., 0., 1., 0.];
const QUAD_I: [u32; 6] = [0, 1, 2, 0, 2, 3];

fn quad_scene() -> S {
    let s = S::new();
    let (st, id) = s.add(&QUAD_V, 12, &QUAD_I);
    assert_ok(st);
    assert_eq!(id, 0);
    assert_ok(s.build());
    s
}

fn up(x: f32, y: f32) -> Ray {
    Ray::new([x, y, -1.0], [0.0, 0.0, 1.0])
}

fn same(a: &Hit, b: &Hit) -> bool {
    let near = |x: f32, y: f32| (x - y).abs() <= 1e-5 * (1.0 + y.abs());
    a.geom_id == b.geom_id
        && (a.geom_id == INVALID_ID
            || (a.prim_id == b.prim_id && near(a.t, b.t) && near(a.u, b.u) && near(a.v, b.v)))
}

use kdray::INVALID_ID;

#[test]
fn status_and_enum_values_are_the_contracts() {
    let st = [
        KDR_OK,
        KDR_ERROR_NULL_POINTER,
        KDR_ERROR_INVALID_ARGUMENT,
        KDR_ERROR_INVALID_GEOMETRY,
        KDR_ERROR_INVALID_STATE,
        KDR_ERROR_OUT_OF_MEMORY,
        KDR_ERROR_IO,
        KDR_ERROR_PARSE,
        KDR_ERROR_INTERNAL,
    ];
    for (i, s) in st.iter().enumerate() {
        assert_eq!(*s as i32, i as i32);
    }
    assert_eq!(KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PLUECKER as u32, 0);
    assert_eq!(KdrIntersector::KDR_INTERSECTOR_WATERTIGHT as u32, 1);
    assert_eq!(KdrIntersector::KDR_INTERSECTOR_MOLLER_TRUMBORE as u32, 2);
    assert_eq!(
        KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PROJECTION as u32,
        3
    );
    assert_eq!(KDR_INVALID_ID, 0xFFFF_FFFF);
    assert_eq!((KDR_TRACE_DEFAULT, KDR_TRACE_NO_MAILBOX), (0, 1));
    assert_eq!(KDR_TRACE_MAILBOX, 2);
}

#[test]
fn static_strings() {
    // SAFETY: static NUL-terminated strings.
    let (v, isa) = unsafe {
        (
            CStr::from_ptr(kdr_version_string()),
            CStr::from_ptr(kdr_isa_name()),
        )
    };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    assert!(["avx512", "avx2", "sse4.1", "scalar"].contains(&isa.to_str().unwrap()));
    assert_eq!(isa.to_str().unwrap(), kdray::kernels::isa_name());
}

#[test]
fn null_pointers_are_named() {
    let s = quad_scene();
    let r = up(0.5, 0.25);
    let mut h = sentinel_hit();
    let mut o = 0i32;
    let mut id = 0u32;
    let mut info = KdrSceneInfo::default();
    let valid = [1i32; 16];
    let rays = RayPacket16::default();
    let mut hits = sentinel_packet();
    let mut occ = [0i32; 16];
    let obj = CString::new("x.obj").unwrap();
    let v = QUAD_V.as_ptr();
    let i = QUAD_I.as_ptr();
    // SAFETY: every non-NULL pointer is valid; the NULL ones are the point.
    unsafe {
        let n = KDR_ERROR_NULL_POINTER;
        assert_err(
            kdr_scene_create(null_mut()),
            n,
            "kdr_scene_create",
            "out_scene is NULL",
        );
        let f = "kdr_scene_add_triangles";
        assert_err(
            kdr_scene_add_triangles(null_mut(), v, 4, 12, i, 2, &mut id),
            n,
            f,
            "scene",
        );
        assert_err(
            kdr_scene_add_triangles(s.0, null(), 4, 12, i, 2, &mut id),
            n,
            f,
            "vertices",
        );
        assert_err(
            kdr_scene_add_triangles(s.0, v, 4, 12, null(), 2, &mut id),
            n,
            f,
            "indices",
        );
        assert_err(
            kdr_scene_add_triangles(s.0, v, 4, 12, i, 2, null_mut()),
            n,
            f,
            "out_geom_id",
        );
        let f = "kdr_scene_add_obj";
        assert_err(
            kdr_scene_add_obj(null_mut(), obj.as_ptr(), &mut id),
            n,
            f,
            "scene",
        );
        assert_err(kdr_scene_add_obj(s.0, null(), &mut id), n, f, "path");
        assert_err(
            kdr_scene_add_obj(s.0, obj.as_ptr(), null_mut()),
            n,
            f,
            "out_geom_id",
        );
        assert_err(
            kdr_scene_build(null_mut(), null()),
            n,
            "kdr_scene_build",
            "scene",
        );
        let f = "kdr_scene_get_info_sized";
        assert_err(kdr_scene_get_info(null(), &mut info), n, f, "scene");
        assert_err(kdr_scene_get_info(s.0, null_mut()), n, f, "out_info");
        let f = "kdr_intersect1";
        assert_err(kdr_intersect1(null(), &r, &mut h, 0), n, f, "scene");
        assert_err(kdr_intersect1(s.0, null(), &mut h, 0), n, f, "ray");
        assert_err(kdr_intersect1(s.0, &r, null_mut(), 0), n, f, "hit");
        let f = "kdr_occluded1";
        assert_err(kdr_occluded1(null(), &r, &mut o, 0), n, f, "scene");
        assert_err(kdr_occluded1(s.0, null(), &mut o, 0), n, f, "ray");
        assert_err(kdr_occluded1(s.0, &r, null_mut(), 0), n, f, "occluded");
        let f = "kdr_intersect16";
        let vp = valid.as_ptr();
        assert_err(
            kdr_intersect16(null(), vp, &rays, &mut hits, 0),
            n,
            f,
            "scene",
        );
        assert_err(
            kdr_intersect16(s.0, null(), &rays, &mut hits, 0),
            n,
            f,
            "valid",
        );
        assert_err(kdr_intersect16(s.0, vp, null(), &mut hits, 0), n, f, "rays");
        assert_err(kdr_intersect16(s.0, vp, &rays, null_mut(), 0), n, f, "hits");
        let f = "kdr_occluded16";
        let op = occ.as_mut_ptr();
        assert_err(kdr_occluded16(null(), vp, &rays, op, 0), n, f, "scene");
        assert_err(kdr_occluded16(s.0, null(), &rays, op, 0), n, f, "valid");
        assert_err(kdr_occluded16(s.0, vp, null(), op, 0), n, f, "rays");
        assert_err(
            kdr_occluded16(s.0, vp, &rays, null_mut(), 0),
            n,
            f,
            "occluded",
        );
        let f = "kdr_intersect_stream";
        assert_err(
            kdr_intersect_stream(null(), &r, &mut h, 1, 0),
            n,
            f,
            "scene",
        );
        assert_err(
            kdr_intersect_stream(s.0, null(), &mut h, 1, 0),
            n,
            f,
            "rays",
        );
        assert_err(
            kdr_intersect_stream(s.0, &r, null_mut(), 1, 0),
            n,
            f,
            "hits",
        );
        let f = "kdr_occluded_stream";
        assert_err(kdr_occluded_stream(null(), &r, &mut o, 1, 0), n, f, "scene");
        assert_err(kdr_occluded_stream(s.0, null(), &mut o, 1, 0), n, f, "rays");
        assert_err(
            kdr_occluded_stream(s.0, &r, null_mut(), 1, 0),
            n,
            f,
            "occluded",
        );
        // Empty arrays may be NULL.
        assert_ok(kdr_intersect_stream(s.0, null(), null_mut(), 0, 0));
        assert_ok(kdr_occluded_stream(s.0, null(), null_mut(), 0, 0));
        // Nothing was written through the valid pointers.
        assert_eq!((h, o, id), (sentinel_hit(), 0, 0));
        assert_eq!(hits, sentinel_packet());
        assert_eq!(occ, [0; 16]);
    }
}

#[test]
fn destroy_null_is_a_noop_and_leaves_the_message() {
    let s = S::new();
    // SAFETY: NULL on purpose.
    let st = unsafe { kdr_intersect1(s.0, null(), null_mut(), 0) };
    assert_eq!(st, KDR_ERROR_NULL_POINTER);
    let before = message();
    // SAFETY: NULL is allowed.
    unsafe {
        kdr_scene_destroy(null_mut());
    }
    let _ = (kdr_version_string(), kdr_isa_name());
    assert_eq!(message(), before, "status-less calls leave the message");
}

#[test]
fn message_is_empty_after_success_and_thread_local() {
    let s = quad_scene();
    let (st, _) = s.hit(&up(0.5, 0.25), 0x100);
    assert_err(st, KDR_ERROR_INVALID_ARGUMENT, "kdr_intersect1", "flags");
    let ptr = s.0 as usize;
    std::thread::spawn(move || {
        assert_eq!(message(), "", "a fresh thread has no message");
        let r = up(0.5, 0.25);
        let mut h = sentinel_hit();
        // SAFETY: the scene outlives this thread (joined below); tracing is thread-safe.
        let st = unsafe { kdr_intersect1(ptr as *const KdrScene, &r, &mut h, 0) };
        assert_ok(st);
        assert_eq!(h.geom_id, 0);
    })
    .join()
    .unwrap();
    assert!(
        message().contains("flags"),
        "another thread's success does not clear this one's"
    );
    assert_ok(s.hit(&up(0.5, 0.25), 0).0);
}

#[test]
fn failed_calls_change_nothing() {
    let s = S::new();
    // Out-of-range index: the exact message, no mesh added, the id untouched.
    let (st, id) = s.add(&QUAD_V, 12, &[0, 1, 2, 0, 7, 3]);
    assert_err(
        st,
        KDR_ERROR_INVALID_GEOMETRY,
        "kdr_scene_add_triangles",
        "index 7 of triangle 1 is out of range (vertex_count 4)",
    );
    assert_eq!(id, 777);
    let (st, id) = s.add(&QUAD_V, 12, &QUAD_I);
    assert_ok(st);
    assert_eq!(id, 0, "the failed add took no id");
    // A failed build leaves an unbuilt scene unbuilt...
    let mut o = options();
    o.traversal_cost = f32::NAN;
    assert_err(
        s.build_with(&o),
        KDR_ERROR_INVALID_ARGUMENT,
        "kdr_scene_build",
        "traversal_cost",
    );
    let (st, info) = s.info();
    assert_eq!(st, KDR_ERROR_INVALID_STATE);
    assert_eq!(info.triangles, 4242, "out_info untouched");
    // ... and a built one built, as it was.
    assert_ok(s.build());
    assert_eq!(s.build_with(&o), KDR_ERROR_INVALID_ARGUMENT);
    let (st, h) = s.hit(&up(0.75, 0.25), 0);
    assert_ok(st);
    assert_eq!((h.geom_id, h.prim_id), (0, 0));
    // Failed traces write nothing.
    let (st, h) = s.hit(&up(0.75, 0.25), 0x8);
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    assert_eq!(h, sentinel_hit());
    let (st, o) = s.occ(&up(0.75, 0.25), 0x8);
    assert_eq!((st, o), (KDR_ERROR_INVALID_ARGUMENT, 5));
    let rays = vec![up(0.75, 0.25); 20];
    let (st, h) = s.stream(&rays, 0x8);
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    assert!(h.iter().all(|h| *h == sentinel_hit()));
    let (st, o) = s.occ_stream(&rays, 0x8);
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    assert!(o.iter().all(|&o| o == 9));
    let p = RayPacket16::default();
    let (st, h) = s.hits16(&[1; 16], &p, 0x8);
    assert_eq!((st, h), (KDR_ERROR_INVALID_ARGUMENT, sentinel_packet()));
    let (st, o) = s.occ16(&[1; 16], &p, 0x8);
    assert_eq!((st, o), (KDR_ERROR_INVALID_ARGUMENT, [9; 16]));
}

#[test]
fn strides_are_checked_and_honoured() {
    let s = S::new();
    for bad in [0usize, 4, 8, 11, 13, 14, 15] {
        let mut id = 777;
        // SAFETY: the stride is rejected before the vertex buffer is read.
        let st = unsafe {
            kdr_scene_add_triangles(s.0, QUAD_V.as_ptr(), 4, bad, QUAD_I.as_ptr(), 2, &mut id)
        };
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_scene_add_triangles",
            "vertex_stride",
        );
        assert_eq!(id, 777);
    }
    // vertex_count * stride overflowing the address space is an argument error, not a crash.
    let mut id = 777;
    // SAFETY: rejected before anything is read.
    let st = unsafe {
        kdr_scene_add_triangles(
            s.0,
            QUAD_V.as_ptr(),
            usize::MAX / 8,
            16,
            QUAD_I.as_ptr(),
            2,
            &mut id,
        )
    };
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    // SAFETY: as above.
    let st = unsafe {
        kdr_scene_add_triangles(
            s.0,
            QUAD_V.as_ptr(),
            4,
            12,
            QUAD_I.as_ptr(),
            usize::MAX / 2,
            &mut id,
        )
    };
    assert_eq!(st, KDR_ERROR_INVALID_ARGUMENT);
    // A 20-byte stride (xyz + 2 attributes), the last vertex without padding after it.
    let mut v = Vec::new();
    for (k, c) in QUAD_V.chunks(3).enumerate() {
        v.extend_from_slice(c);
        if k < 3 {
            v.extend_from_slice(&[f32::NAN, f32::NAN]);
        }
    }
    let (st, id) = s.add(&v, 20, &QUAD_I);
    assert_ok(st);
    assert_eq!(id, 0);
    assert_ok(s.build());
    let (_, h) = s.hit(&up(0.25, 0.75), 0);
    assert_eq!((h.geom_id, h.prim_id), (0, 1));
    assert!((h.u - 0.25).abs() < 1e-5 && (h.v - 0.5).abs() < 1e-5 && (h.t - 1.0).abs() < 1e-6);
}

#[test]
fn ids_hits_and_normals_are_as_documented() {
    let s = S::new();
    assert_eq!(s.add(&QUAD_V, 12, &QUAD_I).1, 0);
    let lifted: Vec<f32> = QUAD_V.chunks(3).flat_map(|c| [c[0], c[1], 2.0]).collect();
    assert_eq!(s.add(&lifted, 12, &QUAD_I).1, 1);
    assert_ok(s.build());
    let (st, h) = s.hit(&up(0.75, 0.25), 0);
    assert_ok(st);
    assert_eq!((h.geom_id, h.prim_id), (0, 0));
    assert!((h.t - 1.0).abs() < 1e-6 && (h.u - 0.5).abs() < 1e-5 && (h.v - 0.25).abs() < 1e-5);
    assert!(
        h.ng[2] > 0.0 && h.ng[0] == 0.0 && h.ng[1] == 0.0,
        "ng along cross(v1-v0, v2-v0)"
    );
    // Two-sided: from above, the z = 2 quad first.
    let (_, h) = s.hit(&Ray::new([0.75, 0.25, 3.0], [0.0, 0.0, -1.0]), 0);
    assert_eq!((h.geom_id, h.prim_id), (1, 0));
    assert!((h.t - 1.0).abs() < 1e-6 && h.ng[2] > 0.0);
}

#[test]
fn closed_interval_and_invalid_rays() {
    let s = quad_scene();
    let mut r = up(0.75, 0.25);
    r.tfar = 1.0;
    assert_eq!(s.hit(&r, 0).1.geom_id, 0, "t == tfar hits");
    assert_eq!(s.occ(&r, 0).1, 1);
    r.tnear = 1.0;
    assert_eq!(s.hit(&r, 0).1.geom_id, 0, "t == tnear hits");
    r.tfar = 0.9999;
    r.tnear = 0.0;
    assert_eq!(s.hit(&r, 0).1.geom_id, INVALID_ID);
    assert_eq!(s.occ(&r, 0).1, 0);
    let (nan, inf) = (f32::NAN, f32::INFINITY);
    let bad = [
        Ray::new([nan, 0.25, -1.0], [0.0, 0.0, 1.0]),
        Ray::new([0.75, inf, -1.0], [0.0, 0.0, 1.0]),
        Ray::new([0.75, 0.25, -1.0], [0.0, nan, 1.0]),
        Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, inf]),
        Ray::new([0.75, 0.25, -1.0], [0.0, 0.0, 0.0]),
        Ray {
            tnear: 2.0,
            tfar: 1.0,
            ..up(0.75, 0.25)
        },
        Ray {
            tnear: nan,
            ..up(0.75, 0.25)
        },
        Ray {
            tfar: nan,
            ..up(0.75, 0.25)
        },
    ];
    for r in &bad {
        let (st, h) = s.hit(r, 0);
        assert_ok(st);
        assert_eq!(h.geom_id, INVALID_ID, "{r:?}");
        assert_eq!(s.occ(r, 0), (KDR_OK, 0), "{r:?}");
    }
    // In a packet and a stream, next to good rays, which still hit.
    let mut p = RayPacket16::default();
    for i in 0..16 {
        let r = if i % 2 == 0 { bad[i / 2] } else { r_good() };
        p.set(i, &r);
    }
    let (st, h) = s.hits16(&[1; 16], &p, 0);
    assert_ok(st);
    let (_, o) = s.occ16(&[1; 16], &p, 0);
    for i in 0..16 {
        assert_eq!(h.geom_id[i] == 0, i % 2 == 1, "lane {i}");
        assert_eq!(o[i], (i % 2) as i32, "lane {i}");
    }
    let stream: Vec<Ray> = (0..16).map(|i| p.get(i)).collect();
    let (_, h) = s.stream(&stream, 0);
    let (_, o) = s.occ_stream(&stream, 0);
    for i in 0..16 {
        assert_eq!(h[i].geom_id == 0, i % 2 == 1);
        assert_eq!(o[i], (i % 2) as i32);
    }
}

fn r_good() -> Ray {
    up(0.75, 0.25)
}

#[test]
fn unknown_flags_are_rejected_everywhere() {
    let s = quad_scene();
    let r = r_good();
    let p = RayPacket16::default();
    for f in [4u32, 0x10, 0x8000_0000, u32::MAX] {
        assert_err(
            s.hit(&r, f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect1",
            "flags",
        );
        assert_err(
            s.occ(&r, f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded1",
            "flags",
        );
        assert_err(
            s.hits16(&[1; 16], &p, f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect16",
            "flags",
        );
        assert_err(
            s.occ16(&[1; 16], &p, f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded16",
            "flags",
        );
        assert_err(
            s.stream(&[r], f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect_stream",
            "flags",
        );
        assert_err(
            s.occ_stream(&[r], f).0,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded_stream",
            "flags",
        );
        // Also with no rays at all.
        assert_eq!(s.occ_stream(&[], f).0, KDR_ERROR_INVALID_ARGUMENT);
        assert_eq!(s.stream(&[], f).0, KDR_ERROR_INVALID_ARGUMENT);
    }
    assert_ok(s.hit(&r, KDR_TRACE_NO_MAILBOX).0);
    assert_ok(s.hits16(&[1; 16], &p, KDR_TRACE_NO_MAILBOX).0);
    assert_ok(s.hits16(&[1; 16], &p, KDR_TRACE_MAILBOX).0);
    assert_ok(
        s.hits16(&[1; 16], &p, KDR_TRACE_MAILBOX | KDR_TRACE_NO_MAILBOX)
            .0,
    );
}

#[test]
fn unbuilt_scenes_refuse_tracing_until_rebuilt() {
    let s = S::new();
    let r = r_good();
    let p = RayPacket16::default();
    let state = KDR_ERROR_INVALID_STATE;
    let check_unbuilt = |s: &S| {
        assert_err(s.hit(&r, 0).0, state, "kdr_intersect1", "not built");
        assert_err(s.occ(&r, 0).0, state, "kdr_occluded1", "not built");
        assert_err(
            s.hits16(&[1; 16], &p, 0).0,
            state,
            "kdr_intersect16",
            "not built",
        );
        assert_err(
            s.occ16(&[1; 16], &p, 0).0,
            state,
            "kdr_occluded16",
            "not built",
        );
        assert_err(
            s.stream(&[r], 0).0,
            state,
            "kdr_intersect_stream",
            "not built",
        );
        assert_err(
            s.occ_stream(&[r], 0).0,
            state,
            "kdr_occluded_stream",
            "not built",
        );
        assert_err(s.info().0, state, "kdr_scene_get_info_sized", "not built");
    };
    check_unbuilt(&s);
    assert_ok(s.add(&QUAD_V, 12, &QUAD_I).0);
    check_unbuilt(&s);
    assert_ok(s.build());
    assert_eq!(s.hit(&r, 0).1.geom_id, 0);
    // Adding a mesh to a built scene unbuilds it.
    let lifted: Vec<f32> = QUAD_V.chunks(3).flat_map(|c| [c[0], c[1], -0.5]).collect();
    assert_eq!(s.add(&lifted, 12, &QUAD_I).1, 1);
    check_unbuilt(&s);
    assert_ok(s.build());
    let (_, h) = s.hit(&r, 0);
    assert_eq!(
        (h.geom_id, s.info().1.triangles),
        (1, 4),
        "the rebuild sees the new mesh"
    );
}

#[test]
fn empty_scenes_build_and_never_hit() {
    let s = S::new();
    assert_ok(s.build());
    let (st, i) = s.info();
    assert_ok(st);
    assert_eq!((i.triangles, i.invalid_triangles, i.references), (0, 0, 0));
    assert_eq!(s.hit(&r_good(), 0).1.geom_id, INVALID_ID);
    assert_eq!(s.occ(&r_good(), 0).1, 0);
    // Empty meshes (NULL arrays, zero counts) take ids and change nothing else.
    let mut id = 777;
    // SAFETY: NULL arrays with zero counts are allowed.
    assert_ok(unsafe { kdr_scene_add_triangles(s.0, null(), 0, 12, null(), 0, &mut id) });
    assert_eq!(id, 0);
    assert_ok(s.build());
    assert_eq!(s.hit(&r_good(), 0).1.geom_id, INVALID_ID);
}

#[test]
fn invalid_triangles_are_counted_kept_and_never_hit() {
    let s = S::new();
    let (nan, inf) = (f32::NAN, f32::INFINITY);
    // Triangle 0: collinear at z = 0.5; 1: a NaN vertex; 2: an infinite one; 3: zero-size;
    // 4: a good one, whose prim_id stays 4.
    let v = [
        0., 0., 0.5, 1., 1., 0.5, 2., 2., 0.5, // collinear
        0., 0., 0.6, 1., 0., 0.6, nan, 1., 0.6, //
        0., 0., 0.7, 1., 0., 0.7, 0., inf, 0.7, //
        0.5, 0.5, 0.8, 0.5, 0.5, 0.8, 0.5, 0.5, 0.8, //
        0., 0., 1.0, 1., 0., 1.0, 0., 1., 1.0,
    ];
    let idx: Vec<u32> = (0..15).collect();
    let (st, id) = s.add(&v, 12, &idx);
    assert_ok(st);
    assert_eq!(id, 0);
    assert_ok(s.build());
    let (_, i) = s.info();
    assert_eq!((i.triangles, i.invalid_triangles), (5, 4));
    for (x, y) in [(0.5f32, 0.5f32), (0.25, 0.25), (0.3, 0.1), (0.1, 0.3)] {
        let (_, h) = s.hit(&Ray::new([x, y, 0.0], [0.0, 0.0, 1.0]), 0);
        assert_eq!((h.geom_id, h.prim_id), (0, 4), "through ({x}, {y})");
        assert!((h.t - 1.0).abs() < 1e-6);
    }
}

#[test]
fn build_options_are_validated_field_by_field() {
    let d = BuildOptions::default();
    let o = options();
    assert_eq!(
        o.intersector,
        KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PLUECKER
    );
    assert_eq!(o.axis_aligned_path, d.axis_aligned_path as u32);
    assert_eq!(o.threads, d.threads);
    assert_eq!(
        (o.traversal_cost, o.intersection_cost),
        (d.kd.traversal_cost, d.kd.intersection_cost)
    );
    assert_eq!(
        (o.max_depth, o.max_leaf_size),
        (d.kd.max_depth, d.kd.max_leaf_size)
    );
    assert!(o.progress.is_none() && o.progress_user.is_null());

    let s = S::new();
    assert_ok(s.add(&QUAD_V, 12, &QUAD_I).0);
    let f = "kdr_scene_build";
    type Change = fn(&mut KdrBuildOptions);
    let bad: [(Change, &str); 10] = [
        (|o| o.threads = u32::MAX, "threads"),
        (|o| o.traversal_cost = f32::NAN, "traversal_cost"),
        (|o| o.traversal_cost = 0.0, "traversal_cost"),
        (|o| o.traversal_cost = f32::INFINITY, "traversal_cost"),
        (|o| o.intersection_cost = -1.0, "intersection_cost"),
        (|o| o.intersection_cost = f32::NAN, "intersection_cost"),
        (|o| o.axis_aligned_path = 2, "axis_aligned_path"),
        (|o| o.max_depth = 65, "max_depth"),
        (|o| o.max_depth = u32::MAX, "max_depth"),
        (|o| o.max_leaf_size = u32::MAX, "max_leaf_size"),
    ];
    for (change, field) in bad {
        let mut o = options();
        change(&mut o);
        assert_err(s.build_with(&o), KDR_ERROR_INVALID_ARGUMENT, f, field);
        assert_eq!(s.info().0, KDR_ERROR_INVALID_STATE, "{field}: not built");
    }
    for raw in [4u32, 99, 0x8000_0000, u32::MAX] {
        let st = build_with_intersector(&s, raw);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            f,
            &format!("intersector {raw}"),
        );
    }
    // Every value of the contract builds, and the scene says which it was built for.
    for k in 0..4 {
        assert_ok(build_with_intersector(&s, k));
        assert_eq!(s.info().1.intersector, k, "intersector {k}");
    }
    let mut o = options();
    o.axis_aligned_path = 0;
    o.threads = 1;
    o.max_depth = 3;
    o.max_leaf_size = 0;
    assert_ok(s.build_with(&o));
    let (_, i) = s.info();
    assert!(i.max_depth <= 3);
    assert_eq!(s.hit(&r_good(), 0).1.geom_id, 0);
}

/// Builds with default options whose `intersector` holds `raw`, as C may store any integer in
/// an enum field. The options stay in a `MaybeUninit` (plain bytes to Rust), so no invalid
/// Rust enum value ever exists on this side either.
fn build_with_intersector(s: &S, raw: u32) -> KdrStatus {
    let mut o = std::mem::MaybeUninit::new(options());
    let at = std::mem::offset_of!(KdrBuildOptions, intersector);
    // SAFETY: the field is 4 bytes at `at` (asserted in src/ffi); the library reads it as a u32.
    unsafe {
        o.as_mut_ptr().cast::<u8>().add(at).cast::<u32>().write(raw);
        kdr_scene_build(s.0, o.as_ptr())
    }
}

#[derive(Default)]
struct Progress {
    fractions: Vec<f32>,
    scene: usize,
    reentry: Vec<KdrStatus>,
}

unsafe extern "C" fn record(user: *mut c_void, f: f32) {
    // SAFETY: the test passes a live `Progress`, used by nobody else during the build.
    let p = unsafe { &mut *user.cast::<Progress>() };
    p.fractions.push(f);
    if p.scene != 0 && p.reentry.is_empty() {
        let s = p.scene as *mut KdrScene;
        let r = r_good();
        let mut h = sentinel_hit();
        let mut id = 0;
        // SAFETY: live scene and pointers; the library must refuse these during its build.
        unsafe {
            p.reentry.push(kdr_intersect1(s, &r, &mut h, 0));
            p.reentry.push(kdr_scene_add_triangles(
                s,
                QUAD_V.as_ptr(),
                4,
                12,
                QUAD_I.as_ptr(),
                2,
                &mut id,
            ));
            p.reentry.push(kdr_scene_build(s, null()));
            p.reentry.push(kdr_scene_set_mesh_mask(s, 0, 1));
            p.reentry
                .push(kdr_scene_set_mesh_filter(s, 0, None, null_mut()));
            // Instancing the scene being built, or adding an instance to it.
            let mut other = null_mut();
            assert_eq!(kdr_scene_create(&mut other), KDR_OK);
            let xfm = [1.0f32, 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0.];
            p.reentry
                .push(kdr_scene_add_instance(other, s, xfm.as_ptr(), &mut id));
            p.reentry
                .push(kdr_scene_add_instance(s, other, xfm.as_ptr(), &mut id));
            kdr_scene_destroy(other);
            kdr_scene_destroy(s);
        }
    }
}

#[test]
fn progress_is_monotone_ends_at_one_and_reentry_is_refused() {
    let s = S::new();
    let sphere = uv_sphere(40, [0.0; 3], 1.0);
    s.add_mesh(&sphere);
    let mut p = Progress {
        scene: s.0 as usize,
        ..Default::default()
    };
    let mut o = options();
    o.progress = Some(record);
    o.progress_user = (&raw mut p).cast();
    assert_ok(s.build_with(&o));
    assert!(!p.fractions.is_empty());
    assert!(
        p.fractions.windows(2).all(|w| w[0] <= w[1]),
        "{:?}",
        p.fractions
    );
    assert!(p.fractions.iter().all(|f| (0.0..=1.0).contains(f)));
    assert_eq!(*p.fractions.last().unwrap(), 1.0);
    assert_eq!(p.reentry, [KDR_ERROR_INVALID_STATE; 7]);
    // The scene survived the destroy attempt, and got no extra mesh.
    assert_eq!(s.info().1.triangles as usize, sphere.triangle_count());
    assert_eq!(
        s.hit(&Ray::new([0.0, 0.0, -5.0], [0.0, 0.0, 1.0]), 0)
            .1
            .geom_id,
        0
    );
}

#[test]
fn scene_info_is_consistent() {
    let s = S::new();
    let (sphere, plane) = (uv_sphere(30, [0.0; 3], 1.0), grid(10, 2, -2.0, 4.0));
    s.add_mesh(&sphere);
    s.add_mesh(&plane);
    assert_ok(s.build());
    let (st, i) = s.info();
    assert_ok(st);
    let n = sphere.triangle_count() + plane.triangle_count();
    assert_eq!(i.triangles, n as u64);
    assert_eq!(i.invalid_triangles, 0);
    assert!(i.axis_aligned_triangles >= 200);
    assert!(i.nodes >= i.leaves && i.leaves >= 1);
    assert!(
        i.references >= n as u64,
        "each valid triangle is in some leaf"
    );
    assert!(i.max_depth <= 64);
    assert_eq!(i.intersector, 0);
    assert!(i.bytes_triangles >= 48 * n as u64);
    assert!(i.bytes_nodes >= 8 * i.nodes);
    assert!(i.bytes_total >= i.bytes_triangles + i.bytes_nodes + i.bytes_references);
    assert!(i.build_seconds >= 0.0 && i.sah_cost.is_finite());
}

/// Rays over a sphere and a grid: from outside, from inside, axis-parallel ones.
fn test_rays(rng: &mut Rng, n: usize) -> Vec<Ray> {
    (0..n)
        .map(|k| match k % 4 {
            0 => {
                let d = rng.unit_vector();
                Ray::new(
                    d.map(|c| -3.0 * c),
                    [d[0] + rng.range(-0.3, 0.3), d[1], d[2]],
                )
            }
            1 => Ray::new(
                [rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), 0.0],
                rng.unit_vector(),
            ),
            2 => Ray::new(
                [rng.range(-1.5, 1.5), rng.range(-1.5, 1.5), 5.0],
                [0.0, 0.0, -1.0],
            ),
            _ => Ray {
                tnear: rng.range(0.0, 2.0),
                tfar: rng.range(2.0, 6.0),
                ..Ray::new([rng.range(-1.0, 1.0), -4.0, 0.2], [0.0, 1.0, 0.0])
            },
        })
        .collect()
}

fn sphere_scene() -> S {
    let s = S::new();
    s.add_mesh(&uv_sphere(24, [0.0; 3], 1.0));
    s.add_mesh(&grid(8, 2, -1.5, 4.0));
    assert_ok(s.build());
    s
}

#[test]
fn single_packet_and_stream_agree() {
    let s = sphere_scene();
    let mut rng = Rng::new(7);
    let rays = test_rays(&mut rng, 16 * 24 + 5);
    let single: Vec<Hit> = rays.iter().map(|r| s.hit(r, 0).1).collect();
    let occ1: Vec<i32> = rays.iter().map(|r| s.occ(r, 0).1).collect();
    assert!(single.iter().filter(|h| h.geom_id != INVALID_ID).count() > rays.len() / 3);
    let (st, stream) = s.stream(&rays, 0);
    assert_ok(st);
    let (_, occ_s) = s.occ_stream(&rays, KDR_TRACE_MAILBOX);
    for k in 0..rays.len() {
        assert!(
            same(&stream[k], &single[k]),
            "ray {k}: {:?} vs {:?}",
            stream[k],
            single[k]
        );
        assert_eq!(occ_s[k], occ1[k], "ray {k}");
        assert_eq!(occ1[k], (single[k].geom_id != INVALID_ID) as i32);
    }
    for (c, chunk) in rays.chunks_exact(16).enumerate() {
        let mut p = RayPacket16::default();
        let mut valid = [0i32; 16];
        for (i, r) in chunk.iter().enumerate() {
            // Inactive lanes hold garbage that must not be read.
            valid[i] = ((i + c) % 5 != 0) as i32 * (i as i32 + 1);
            let junk = Ray {
                org: [f32::NAN; 3],
                ..*r
            };
            p.set(i, if valid[i] != 0 { r } else { &junk });
        }
        let (st, h) = s.hits16(&valid, &p, 0);
        assert_ok(st);
        let (_, o) = s.occ16(&valid, &p, 0);
        for i in 0..16 {
            if valid[i] != 0 {
                assert!(same(&h.get(i), &single[c * 16 + i]), "packet {c} lane {i}");
                assert_eq!(o[i], occ1[c * 16 + i]);
            } else {
                assert_eq!(
                    h.get(i),
                    sentinel_hit().clone(),
                    "inactive lane {i} written"
                );
                assert_eq!(o[i], 9, "inactive lane {i} written");
            }
        }
    }
}

/// A packet at `offset` bytes into a 64-byte aligned buffer (so not 64-byte aligned for offset
/// 4, 8, ...).
#[repr(C, align(64))]
struct Buf([u8; 1024 + 64]);

#[test]
fn misaligned_packets_are_accepted_lane_by_lane() {
    let s = sphere_scene();
    let mut rng = Rng::new(11);
    let rays = test_rays(&mut rng, 16);
    let valid: [i32; 16] = std::array::from_fn(|i| (i % 3 != 2) as i32);
    let mut p = RayPacket16::default();
    for (i, r) in rays.iter().enumerate() {
        p.set(i, r);
    }
    let (_, want) = s.hits16(&valid, &p, 0);
    let (_, want_o) = s.occ16(&valid, &p, 0);
    for offset in [4usize, 20, 36] {
        let mut rb = Buf([0; 1088]);
        let mut hb = Buf([0; 1088]);
        let rp = rb.0.as_mut_ptr().wrapping_add(offset).cast::<RayPacket16>();
        let hp = hb.0.as_mut_ptr().wrapping_add(offset).cast::<HitPacket16>();
        let op = hb.0.as_mut_ptr().wrapping_add(offset + 600).cast::<i32>();
        // SAFETY: in-bounds raw writes and reads at the given offsets; unaligned on purpose.
        unsafe {
            rp.write_unaligned(p);
            hp.write_unaligned(sentinel_packet());
            for i in 0..16 {
                op.add(i).write_unaligned(9);
            }
            assert_ok(kdr_intersect16(s.0, valid.as_ptr(), rp, hp, 0));
            assert_ok(kdr_occluded16(s.0, valid.as_ptr(), rp, op, 0));
            let got = hp.read_unaligned();
            for i in 0..16 {
                let o = op.add(i).read_unaligned();
                if valid[i] != 0 {
                    assert_eq!(got.get(i), want.get(i), "offset {offset} lane {i}");
                    assert_eq!(o, want_o[i]);
                } else {
                    assert_eq!(
                        got.get(i),
                        sentinel_hit(),
                        "offset {offset}: inactive lane {i}"
                    );
                    assert_eq!(o, 9);
                }
            }
        }
    }
}

#[test]
fn misaligned_single_rays_are_accepted() {
    let s = sphere_scene();
    let mut rng = Rng::new(12);
    let mut hits = 0;
    for r in test_rays(&mut rng, 64) {
        let (mut want, mut want_o) = (sentinel_hit(), 9);
        // SAFETY: valid pointers to locals.
        unsafe {
            assert_ok(kdr_intersect1(s.0, &r, &mut want, 0));
            assert_ok(kdr_occluded1(s.0, &r, &mut want_o, 0));
        }
        hits += want.is_hit() as usize;
        for offset in [1usize, 2, 7] {
            let mut rb = Buf([0; 1088]);
            let mut hb = Buf([0; 1088]);
            let rp = rb.0.as_mut_ptr().wrapping_add(offset).cast::<Ray>();
            let hp = hb.0.as_mut_ptr().wrapping_add(offset).cast::<Hit>();
            let op = hb.0.as_mut_ptr().wrapping_add(offset + 64).cast::<i32>();
            // SAFETY: in-bounds raw writes and reads at the given offsets; unaligned on purpose.
            unsafe {
                rp.write_unaligned(r);
                assert_ok(kdr_intersect1(s.0, rp, hp, 0));
                assert_ok(kdr_occluded1(s.0, rp, op, 0));
                assert_eq!(hp.read_unaligned(), want, "offset {offset}");
                assert_eq!(op.read_unaligned(), want_o, "offset {offset}");
            }
        }
    }
    assert!(hits > 8, "{hits} of 64 rays hit");
}

#[test]
fn overlapping_or_misaligned_arrays_are_refused() {
    let s = quad_scene();
    let mut buf = Buf([0; 1088]);
    let b = buf.0.as_mut_ptr();
    let valid = [1i32; 16];
    // SAFETY: in-bounds pointers into `buf`; the library must refuse before touching them.
    unsafe {
        let st = kdr_intersect16(s.0, valid.as_ptr(), b.cast(), b.add(256).cast(), 0);
        assert_err(st, KDR_ERROR_INVALID_ARGUMENT, "kdr_intersect16", "overlap");
        let st = kdr_intersect_stream(s.0, b.cast(), b.add(32).cast(), 4, 0);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect_stream",
            "overlap",
        );
        let st = kdr_occluded_stream(s.0, b.cast(), b.add(64).cast(), 4, 0);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_occluded_stream",
            "overlap",
        );
        let st = kdr_intersect_stream(s.0, b.add(2).cast(), b.add(512).cast(), 4, 0);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_intersect_stream",
            "rays",
        );
        let st = kdr_scene_add_triangles(s.0, b.add(1).cast(), 3, 12, QUAD_I.as_ptr(), 1, &mut 0);
        assert_err(
            st,
            KDR_ERROR_INVALID_ARGUMENT,
            "kdr_scene_add_triangles",
            "vertices",
        );
    }
}

#[test]
fn a_built_scene_is_traced_from_many_threads_at_once() {
    let s = sphere_scene();
    let mut rng = Rng::new(3);
    let rays = test_rays(&mut rng, 400);
    let want: Vec<Hit> = rays.iter().map(|r| s.hit(r, 0).1).collect();
    let ptr = s.0 as usize;
    std::thread::scope(|sc| {
        for t in 0..4 {
            let (rays, want) = (&rays, &want);
            sc.spawn(move || {
                let s = std::mem::ManuallyDrop::new(S(ptr as *mut KdrScene));
                for k in (t..rays.len()).step_by(3) {
                    assert_eq!(s.hit(&rays[k], 0).1, want[k]);
                }
                let (st, h) = s.stream(rays, 0);
                assert_ok(st);
                assert_eq!(&h, want);
            });
        }
    });
}

#[test]
fn obj_files_report_io_and_parse_errors_with_the_path() {
    let dir = std::env::temp_dir().join(format!("kdray-contract-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = S::new();
    let add = |p: &std::path::Path| {
        let c = CString::new(p.to_str().unwrap()).unwrap();
        let mut id = 777;
        // SAFETY: live scene, NUL-terminated path, valid out-pointer.
        let st = unsafe { kdr_scene_add_obj(s.0, c.as_ptr(), &mut id) };
        (st, id)
    };
    let missing = dir.join("missing.obj");
    let (st, id) = add(&missing);
    assert_err(
        st,
        KDR_ERROR_IO,
        "kdr_scene_add_obj",
        missing.to_str().unwrap(),
    );
    assert_eq!(id, 777);
    let bad = dir.join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n").unwrap();
    assert_err(
        add(&bad).0,
        KDR_ERROR_PARSE,
        "kdr_scene_add_obj",
        bad.to_str().unwrap(),
    );
    let oob = dir.join("oob.obj");
    std::fs::write(&oob, "v 0 0 0\nv 1 0 0\nf 1 2 9\n").unwrap();
    assert_ne!(add(&oob).0, KDR_OK);
    // Indices tobj would turn into huge offsets (fuzz finding: a relative texture index before
    // the first one overflowed inside tobj): refused as parse errors that name the index.
    for (name, text, what) in [
        (
            "vt-before-first.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 8 0\nf 1/-3 2/1 3/1\n",
            "texture coordinate index -3",
        ),
        (
            "zero.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
            "position index 0",
        ),
        (
            "vn-past-last.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//2\n",
            "normal index 2",
        ),
        (
            "huge.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9223372036854775807\n",
            "position index 9223372036854775807",
        ),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let (st, id) = add(&p);
        assert_err(st, KDR_ERROR_PARSE, "kdr_scene_add_obj", what);
        assert_eq!(id, 777);
    }
    // Relative indices and indices of vertices that come later in the file are fine (this mesh
    // lies above the quad below, which the test ray meets first).
    let fine = dir.join("relative-and-ahead.obj");
    std::fs::write(&fine, "f 1 2 3\nv 0 0 5\nv 1 0 5\nv 0 1 5\nf -3 -2 -1\n").unwrap();
    let (st, id) = add(&fine);
    assert_ok(st);
    assert_eq!(id, 0, "failed loads took no id");
    let good = dir.join("quad.obj");
    std::fs::write(&good, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
    let (st, id) = add(&good);
    assert_ok(st);
    assert_eq!(id, 1, "failed loads took no id");
    // SAFETY: a non-UTF-8 NUL-terminated path.
    let st = unsafe { kdr_scene_add_obj(s.0, c"\xff\xfe.obj".as_ptr(), &mut 0) };
    assert_err(st, KDR_ERROR_INVALID_ARGUMENT, "kdr_scene_add_obj", "UTF-8");
    assert_ok(s.build());
    assert_eq!(s.info().1.triangles, 4);
    assert_eq!(s.hit(&r_good(), 0).1.geom_id, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_real_scene_loads_and_hits_through_the_c_api() {
    let Some(path) = scene_file("bunny.obj") else {
        return;
    };
    let s = S::new();
    let c = CString::new(path.to_str().unwrap()).unwrap();
    let mut id = 777;
    // SAFETY: live scene, NUL-terminated path.
    assert_ok(unsafe { kdr_scene_add_obj(s.0, c.as_ptr(), &mut id) });
    assert_eq!(id, 0);
    assert_ok(s.build());
    let (_, i) = s.info();
    assert_eq!(i.triangles, 69_451);
    let mesh = kdray::geometry::obj::load_obj(&path).unwrap();
    let mut rng = Rng::new(5);
    let (lo, hi) =
        mesh.vertices()
            .unwrap()
            .iter()
            .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), v| {
                (
                    std::array::from_fn(|k| lo[k].min(v[k])),
                    std::array::from_fn(|k| hi[k].max(v[k])),
                )
            });
    let c: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let (mut hits, mut ties) = (0, 0);
    for _ in 0..200 {
        let d = rng.unit_vector();
        let o: [f32; 3] =
            std::array::from_fn(|k| c[k] - d[k] * 2.0 * (hi[k] - lo[k]).abs().max(0.1));
        let r = Ray::new(o, d);
        let (st, h) = s.hit(&r, 0);
        assert_eq!(st, KdrStatus::KDR_OK);
        let want =
            kdray::reference::all_hits(std::slice::from_ref(&mesh), r.org, r.dir, r.tnear, r.tfar);
        let Some(w) = want.first() else {
            assert_eq!(
                h.geom_id, INVALID_ID,
                "a hit the reference does not have: {r:?}"
            );
            continue;
        };
        // Every reference hit is found, on the same triangle, at its t.
        assert_ne!(h.geom_id, INVALID_ID, "missed {w:?} for {r:?}");
        hits += 1;
        assert!(
            (h.t as f64 - w.t).abs() <= 1e-5 * w.t.abs(),
            "t {} but reference {w:?} for {r:?}",
            h.t
        );
        if (h.geom_id, h.prim_id) != (w.geom_id, w.prim_id) {
            // A tie: the ray meets two triangles at the same point (a shared edge or vertex,
            // which the closed-interval reference hits in both). Allowed only if the reference
            // also hits the reported triangle, at the closest t to within f64 rounding of the
            // two planes' arithmetic (1e-12 relative; an f32 ulp is 6e-8).
            let tie = want.iter().any(|x| {
                (x.geom_id, x.prim_id) == (h.geom_id, h.prim_id)
                    && (x.t - w.t).abs() <= 1e-12 * w.t.abs()
            });
            assert!(
                tie,
                "hit {h:?} but reference {:?} for {r:?}",
                &want[..want.len().min(3)]
            );
            ties += 1;
        }
    }
    println!("{hits} hits, {ties} ties at shared edges or vertices");
    // Measured: 183 hits, 0 ties (seed 5). A tie needs a ray exactly through an edge, which
    // random rays almost never meet: more than a couple means ids are compared loosely.
    assert!(ties <= 2, "{ties} ties of {hits} hits");
    assert!(hits > 50, "{hits} hits of 200 rays at the bunny's centre");
}

#[test]
fn garbage_in_is_a_status_not_a_crash() {
    let s = S::new();
    s.add_mesh(&uv_sphere(8, [0.0; 3], 1.0));
    let mut rng = Rng::new(99);
    let bits = |rng: &mut Rng| f32::from_bits(rng.next_u64() as u32);
    for k in 0..200 {
        let mut o = options();
        match k % 6 {
            0 => o.traversal_cost = bits(&mut rng),
            1 => o.intersection_cost = bits(&mut rng),
            2 => o.max_depth = rng.next_u64() as u32 % 100,
            3 => o.max_leaf_size = rng.next_u64() as u32,
            4 => o.threads = [0, 1, 2, 1025, u32::MAX][k / 6 % 5],
            _ => {}
        }
        let st = if k % 6 == 5 {
            build_with_intersector(&s, rng.next_u64() as u32 % 8)
        } else {
            s.build_with(&o)
        };
        assert!(
            matches!(st, KDR_OK | KDR_ERROR_INVALID_ARGUMENT),
            "{st:?}: {}",
            message()
        );
    }
    assert_ok(s.build());
    // Rays of arbitrary bits: every call succeeds, and a hit is within the ray's interval.
    let rays: Vec<Ray> = (0..512)
        .map(|_| Ray {
            org: [bits(&mut rng), bits(&mut rng), bits(&mut rng)],
            tnear: bits(&mut rng),
            dir: [bits(&mut rng), bits(&mut rng), bits(&mut rng)],
            tfar: bits(&mut rng),
        })
        .collect();
    let (st, hits) = s.stream(&rays, 0);
    assert_ok(st);
    for (r, h) in rays.iter().zip(&hits) {
        if h.geom_id != INVALID_ID {
            assert!(r.tnear <= h.t && h.t <= r.tfar, "{r:?} {h:?}");
        }
        assert_ok(s.hit(r, 0).0);
    }
    for c in rays.chunks_exact(16) {
        let mut p = RayPacket16::default();
        for (i, r) in c.iter().enumerate() {
            p.set(i, r);
        }
        let valid = std::array::from_fn(|_| rng.next_u64() as i32);
        assert_ok(s.hits16(&valid, &p, 0).0);
        assert_ok(s.occ16(&valid, &p, 0).0);
    }
}
