//! Shared by the fuzz targets: a byte reader, hostile float values, and "build, then trace a few
//! rays through every entry point" over the C ABI. Any status is acceptable except
//! `KDR_ERROR_INTERNAL` (a panic caught at the boundary: a bug); a crash, hang or sanitizer
//! report is a bug as well.
#![allow(dead_code)]

use kdray::ffi::*;
use kdray::{Hit, HitPacket16, Ray, RayPacket16};

/// Reads the fuzzer's bytes front to back; zeros once they run out.
pub struct Bytes<'a>(pub &'a [u8]);

impl Bytes<'_> {
    pub fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    /// A float that is often one of the values kernels get wrong, else arbitrary bits.
    pub fn f32(&mut self) -> f32 {
        const SPECIAL: [f32; 16] = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MIN_POSITIVE,
            1.0e-45, // the smallest denormal
            -1.0e-40,
            1.0e38,
            -1.0e38,
            f32::MAX,
            f32::EPSILON,
            1.0e-20,
        ];
        let tag = self.u8();
        if tag < 128 {
            SPECIAL[(tag % 16) as usize]
        } else if tag < 192 {
            // Small integers and halves: shared edges and axis-aligned triangles.
            (self.u8() as i8) as f32 * 0.5
        } else {
            f32::from_bits(self.u32())
        }
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

#[track_caller]
pub fn no_internal(st: KdrStatus) -> KdrStatus {
    if st == KdrStatus::KDR_ERROR_INTERNAL {
        // SAFETY: never NULL, NUL-terminated.
        let m = unsafe { std::ffi::CStr::from_ptr(kdr_last_error_message()) };
        panic!("KDR_ERROR_INTERNAL (a caught panic): {m:?}");
    }
    st
}

pub struct Scene(pub *mut KdrScene);

impl Scene {
    pub fn new() -> Scene {
        let mut p = std::ptr::null_mut();
        // SAFETY: a valid out-pointer.
        assert_eq!(unsafe { kdr_scene_create(&mut p) }, KdrStatus::KDR_OK);
        Scene(p)
    }
}

impl Drop for Scene {
    fn drop(&mut self) {
        // SAFETY: created by kdr_scene_create, destroyed once.
        unsafe { kdr_scene_destroy(self.0) };
    }
}

/// Build options from the bytes: sometimes NULL (defaults), sometimes the defaults with arbitrary
/// fields, including invalid ones (which must be refused, not obeyed).
pub fn build(s: &Scene, b: &mut Bytes) -> KdrStatus {
    let mode = b.u8();
    if mode % 4 == 0 {
        // SAFETY: live scene; NULL options = defaults.
        let st = no_internal(unsafe { kdr_scene_build(s.0, std::ptr::null()) });
        if st == KdrStatus::KDR_OK {
            check_budget(s);
        }
        return st;
    }
    let mut o = std::mem::MaybeUninit::<KdrBuildOptions>::uninit();
    // SAFETY: init fills every field.
    let mut o = unsafe {
        kdr_build_options_init(o.as_mut_ptr());
        o.assume_init()
    };
    // The global pool (threads = 0): a pool of its own per build would let its worker threads
    // exit after the build returns, which LeakSanitizer reports as a leak at the end of the
    // input (transient: the memory is freed when those threads finish).
    o.threads = 0;
    if mode & 4 != 0 {
        o.traversal_cost = b.f32();
        o.intersection_cost = b.f32();
    }
    if mode & 8 != 0 {
        o.max_depth = b.u8() as u32;
        o.max_leaf_size = b.u8() as u32;
    }
    if mode & 16 != 0 {
        o.axis_aligned_path = (b.u8() % 3) as u32;
    }
    // Bits 5-6: the intersector (each has its own records and kernel in every path).
    o.intersector = match (mode >> 5) & 3 {
        0 => KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PLUECKER,
        1 => KdrIntersector::KDR_INTERSECTOR_WATERTIGHT,
        2 => KdrIntersector::KDR_INTERSECTOR_MOLLER_TRUMBORE,
        _ => KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PROJECTION,
    };
    // Bit 7: the FAST build (its bounds and traversal rules are the same as HIGH's).
    if mode & 128 != 0 {
        o.quality = KdrBuildQuality::KDR_BUILD_QUALITY_FAST;
    }
    // Bits 0-1 (not both zero here): the structures, each set every path must trace alike.
    o.structures = (mode & 3) as u32;
    // SAFETY: live scene, initialised options, NULL progress.
    let st = no_internal(unsafe { kdr_scene_build(s.0, &o) });
    if st == KdrStatus::KDR_OK {
        check_budget(s);
    }
    st
}

/// Whatever the input, a built tree holds at most 12 references per valid triangle (the build's
/// reference budget, `kdray::kdtree::DEFAULT_REFERENCE_BUDGET`).
pub fn check_budget(s: &Scene) {
    let mut info = KdrSceneInfo::default();
    // SAFETY: live, built scene; a valid out-pointer.
    assert_eq!(
        unsafe { kdr_scene_get_info(s.0, &mut info) },
        KdrStatus::KDR_OK
    );
    let valid = info.triangles - info.invalid_triangles;
    assert!(
        info.references <= 12 * valid,
        "{} references for {valid} triangles",
        info.references
    );
}

/// A ray component: as `Bytes::f32`, except that tags 119-127 (which `Bytes::f32` maps to the
/// special values again) give the values at and just beyond the edges of the ray domain
/// (`Ray::is_valid`): the largest magnitude allowed, one ulp under and over it, the smallest
/// largest direction component, one ulp over and under it, and a tiny and a huge value well
/// inside, each with a sign from the next byte. Inputs that never use those tags read as before.
fn component(b: &mut Bytes) -> f32 {
    let tag = match b.0.first() {
        Some(&t @ 119..=127) => t,
        _ => return b.f32(),
    };
    b.u8();
    let (max, min) = (Ray::MAX_COMPONENT, Ray::MIN_DIRECTION);
    let up = |x: f32| f32::from_bits(x.to_bits() + 1);
    let down = |x: f32| f32::from_bits(x.to_bits() - 1);
    let v = match tag {
        119 => max,
        120 => down(max),
        121 => up(max),
        122 => min,
        123 => up(min),
        124 => down(min),
        125 => 4.0 * min,
        126 => 0.25 * max,
        _ => 2.0 * max,
    };
    if b.u8() & 1 != 0 { -v } else { v }
}

/// A ray of fuzzed components (`component`). A `tfar` whose tag byte is 118 is `tnear` itself:
/// an interval of one point.
fn ray(b: &mut Bytes) -> Ray {
    let org = [component(b), component(b), component(b)];
    let tnear = component(b);
    let dir = [component(b), component(b), component(b)];
    let tfar = if b.0.first() == Some(&118) {
        b.u8();
        tnear
    } else {
        component(b)
    };
    Ray {
        org,
        tnear,
        dir,
        tfar,
    }
}

/// Traces rays from the rest of the bytes (at least one) through the single, packet and stream
/// calls; the three must agree on which triangle is hit (the contract's "same hits" rule).
pub fn trace(s: &Scene, b: &mut Bytes, built: bool) {
    let mut rays: Vec<Ray> = Vec::new();
    loop {
        rays.push(ray(b));
        if b.is_empty() || rays.len() == 20 {
            break;
        }
    }
    // Bit 0: mailbox off, bit 1: on (off wins): every combination the contract allows.
    let flags = b.u8() as u32 & (KDR_TRACE_NO_MAILBOX | KDR_TRACE_MAILBOX);
    let want = if built {
        KdrStatus::KDR_OK
    } else {
        KdrStatus::KDR_ERROR_INVALID_STATE
    };
    let mut single = Vec::new();
    for r in &rays {
        let mut h = Hit::MISS;
        let mut o = 7;
        // SAFETY: live scene, valid ray and out-pointers.
        unsafe {
            assert_eq!(no_internal(kdr_intersect1(s.0, r, &mut h, flags)), want);
            assert_eq!(no_internal(kdr_occluded1(s.0, r, &mut o, flags)), want);
        }
        if built {
            assert!(o == 0 || o == 1);
            assert_eq!(
                h.is_hit(),
                o == 1,
                "intersect1 and occluded1 disagree on {r:?}"
            );
            if h.is_hit() {
                assert!(h.t >= r.tnear && h.t <= r.tfar, "{h:?} outside {r:?}");
            }
        }
        single.push(h);
    }
    let mut packet = RayPacket16::default();
    let mut valid = [0i32; 16];
    for (i, r) in rays.iter().take(16).enumerate() {
        packet.set(i, r);
        valid[i] = 1;
    }
    let mut hits = HitPacket16::default();
    let mut occ = [9i32; 16];
    // SAFETY: live scene, 16 lane flags, aligned packets.
    unsafe {
        assert_eq!(
            no_internal(kdr_intersect16(
                s.0,
                valid.as_ptr(),
                &packet,
                &mut hits,
                flags
            )),
            want
        );
        assert_eq!(
            no_internal(kdr_occluded16(
                s.0,
                valid.as_ptr(),
                &packet,
                occ.as_mut_ptr(),
                flags
            )),
            want
        );
    }
    let mut stream = vec![Hit::MISS; rays.len()];
    let mut socc = vec![9i32; rays.len()];
    // SAFETY: live scene; `rays`, `stream` and `socc` hold `rays.len()` elements.
    unsafe {
        assert_eq!(
            no_internal(kdr_intersect_stream(
                s.0,
                rays.as_ptr(),
                stream.as_mut_ptr(),
                rays.len(),
                flags
            )),
            want
        );
        assert_eq!(
            no_internal(kdr_occluded_stream(
                s.0,
                rays.as_ptr(),
                socc.as_mut_ptr(),
                rays.len(),
                flags
            )),
            want
        );
    }
    if !built {
        return;
    }
    for (i, h) in single.iter().enumerate() {
        let same = |o: &Hit| o.geom_id == h.geom_id && o.prim_id == h.prim_id;
        assert!(same(&stream[i]), "stream differs on {:?}", rays[i]);
        assert_eq!(
            socc[i],
            h.is_hit() as i32,
            "occluded_stream on {:?}",
            rays[i]
        );
        if i < 16 {
            assert!(same(&hits.get(i)), "packet differs on {:?}", rays[i]);
            assert_eq!(occ[i], h.is_hit() as i32, "occluded16 on {:?}", rays[i]);
        } else {
            assert_eq!(occ.get(i), None);
        }
    }
    for i in rays.len().min(16)..16 {
        assert_eq!(occ[i], 9, "inactive lane {i} written");
        assert_eq!(hits.geom_id[i], u32::MAX, "inactive lane {i} written");
    }
    trace_hooked(s, b, &rays, flags);
}

/// What a fuzzed filter keeps: the triangles whose `prim_id` has bit `bit` equal to `value`;
/// pure, so every path must keep the same hits. Counts its calls and checks each candidate.
struct Keep {
    bit: u32,
    value: u32,
    calls: usize,
}

extern "C" fn keep(user: *mut std::ffi::c_void, c: *const kdray::Candidate) -> i32 {
    // SAFETY: the `Keep` given with this filter, on this thread; a live candidate.
    let (k, c) = unsafe { (&mut *(user as *mut Keep), &*c) };
    k.calls += 1;
    assert!(c.occlusion <= 1 && c.ray_index < 20, "{c:?}");
    assert!(c.u >= 0.0 && c.v >= 0.0 && c.u + c.v <= 1.0 + 1e-6, "{c:?}");
    (c.prim_id >> k.bit & 1 == k.value) as i32
}

/// The same rays with a mask on mesh 0 and a filter on mesh 1 (when the scene has them), through
/// the `_args` calls with a fuzzed ray mask: single, packet and stream calls must agree, and
/// closest hit with occlusion; then both removed.
fn trace_hooked(s: &Scene, b: &mut Bytes, rays: &[Ray], flags: u32) {
    let mut keeper = Keep {
        bit: b.u8() as u32 % 4,
        value: b.u8() as u32 & 1,
        calls: 0,
    };
    let (mesh_mask, ray_mask) = (b.u32(), b.u32());
    let args = kdray::TraceArgs {
        flags,
        mask: ray_mask,
    };
    let user = &mut keeper as *mut Keep as *mut std::ffi::c_void;
    // SAFETY: live scene; `keeper` outlives every trace below (the filter is removed at the end).
    unsafe {
        // Unknown meshes are refused (INVALID_ARGUMENT): any status but INTERNAL is fine.
        no_internal(kdr_scene_set_mesh_mask(s.0, 0, mesh_mask));
        no_internal(kdr_scene_set_mesh_filter(s.0, 1, Some(keep), user));
    }
    let mut single = Vec::new();
    for r in rays {
        let mut h = Hit::MISS;
        let mut o = 7;
        // SAFETY: live scene, valid ray and out-pointers.
        let st = unsafe {
            no_internal(kdr_intersect1_args(s.0, r, &mut h, &args));
            no_internal(kdr_occluded1_args(s.0, r, &mut o, &args))
        };
        if st == KdrStatus::KDR_OK {
            assert_eq!(h.is_hit(), o == 1, "hooked intersect1 and occluded1 on {r:?}");
        }
        single.push((st, h));
    }
    let mut packet = RayPacket16::default();
    let mut valid = [0i32; 16];
    for (i, r) in rays.iter().take(16).enumerate() {
        packet.set(i, r);
        valid[i] = 1;
    }
    let mut hits = HitPacket16::default();
    let mut occ = [9i32; 16];
    let mut stream = vec![Hit::MISS; rays.len()];
    // SAFETY: live scene, 16 lane flags, aligned packets; `rays` and `stream` hold as many.
    let st = unsafe {
        no_internal(kdr_intersect16_args(s.0, valid.as_ptr(), &packet, &mut hits, &args));
        no_internal(kdr_occluded16_args(s.0, valid.as_ptr(), &packet, occ.as_mut_ptr(), &args));
        no_internal(kdr_intersect_stream_args(
            s.0,
            rays.as_ptr(),
            stream.as_mut_ptr(),
            rays.len(),
            &args,
        ))
    };
    if st == KdrStatus::KDR_OK {
        for (i, (sst, h)) in single.iter().enumerate() {
            assert_eq!(*sst, KdrStatus::KDR_OK);
            let same = |o: &Hit| o.geom_id == h.geom_id && o.prim_id == h.prim_id;
            assert!(same(&stream[i]), "hooked stream differs on {:?}", rays[i]);
            if i < 16 {
                assert!(same(&hits.get(i)), "hooked packet differs on {:?}", rays[i]);
                assert_eq!(occ[i], h.is_hit() as i32, "hooked occluded16 on {:?}", rays[i]);
            }
        }
    }
    // SAFETY: live scene.
    unsafe {
        no_internal(kdr_scene_set_mesh_mask(s.0, 0, !0));
        no_internal(kdr_scene_set_mesh_filter(s.0, 1, None, std::ptr::null_mut()));
    }
}
