//! Intel Embree 3, loaded at run time (dlopen), for the benches that measure kdray beside it
//! without linking it: a bench built here runs on machines without Embree, which then only
//! lose Embree's figures. [`Embree::load`] tries `libembree3.so.3`, then `libembree3.so`
//! (Debian: `apt-get install libembree-dev`), or only the file `KDRAY_EMBREE_LIB` names;
//! `KDRAY_NO_EMBREE=1` skips loading, as if absent.
//!
//! The C API is declared here by hand, the part the benches call: device, scene (flags, build
//! quality), one triangle geometry per mesh with its own copy of the vertices and indices
//! (`rtcSetNewGeometryBuffer`), `rtcIntersect1`/`rtcOccluded1` and
//! `rtcIntersect16`/`rtcOccluded16`. Enum values and struct layouts are those of
//! `/usr/include/embree3` 3.13.5 (`RTC_MAX_INSTANCE_LEVEL_COUNT` 1, `RTC_MIN_WIDTH` 0); the
//! sizes and offsets are asserted below at compile time (checked against the header with a C
//! program printing `sizeof`/`offsetof`: RTCRayHit 80, hit at 48; RTCRayHit16 1280, hit at 768;
//! RTCIntersectContext 24, filter at 8, instID at 16).
//!
//! Semantics beside kdray's: Embree reports a hit for `tnear < t <= tfar` (its triangle
//! intersectors' depth test), kdray for `tnear <= t <= tfar`; a miss leaves `geomID` at
//! `RTC_INVALID_GEOMETRY_ID` (`u32::MAX`, kdray's `INVALID_ID` too). Barycentrics, `primID`
//! and `geomID` (the mesh's index: geometries are attached in order) mean what kdray's do.

#![allow(dead_code)] // each bench uses a different part

use kdray::{Hit, Mesh, Ray};
use std::ffi::{CStr, c_char, c_int, c_void};

/// `RTC_SCENE_FLAG_ROBUST`: "avoid optimizations that reduce arithmetic accuracy".
pub const SCENE_FLAG_ROBUST: u32 = 1 << 2;
const SCENE_FLAG_NONE: u32 = 0;
/// `RTC_BUILD_QUALITY_HIGH`: what benches/embree.sh compares kdray's SAH tree with.
pub const BUILD_QUALITY_HIGH: u32 = 2;
const GEOMETRY_TYPE_TRIANGLE: u32 = 0;
const BUFFER_TYPE_INDEX: u32 = 0;
const BUFFER_TYPE_VERTEX: u32 = 1;
const FORMAT_UINT3: u32 = 0x5003;
const FORMAT_FLOAT3: u32 = 0x9003;
const INTERSECT_CONTEXT_FLAG_INCOHERENT: u32 = 0;
const INTERSECT_CONTEXT_FLAG_COHERENT: u32 = 1;
const INVALID_GEOMETRY_ID: u32 = u32::MAX;
const DEVICE_PROPERTY_VERSION: u32 = 0;
const DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED: u32 = 33;
const DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED: u32 = 34;

type Device = *mut c_void;
type Scene = *mut c_void;
type Geometry = *mut c_void;

/// `struct RTCRay` (16-byte aligned).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default)]
struct RtcRay {
    org: [f32; 3],
    tnear: f32,
    dir: [f32; 3],
    time: f32,
    tfar: f32,
    mask: u32,
    id: u32,
    flags: u32,
}

/// `struct RTCHit` (16-byte aligned).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default)]
struct RtcHit {
    ng: [f32; 3],
    u: f32,
    v: f32,
    prim_id: u32,
    geom_id: u32,
    inst_id: [u32; 1],
}

/// `struct RTCRayHit`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
struct RtcRayHit {
    ray: RtcRay,
    hit: RtcHit,
}

/// `struct RTCRay16` (64-byte aligned, one array per field).
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
struct RtcRay16 {
    org_x: [f32; 16],
    org_y: [f32; 16],
    org_z: [f32; 16],
    tnear: [f32; 16],
    dir_x: [f32; 16],
    dir_y: [f32; 16],
    dir_z: [f32; 16],
    time: [f32; 16],
    tfar: [f32; 16],
    mask: [u32; 16],
    id: [u32; 16],
    flags: [u32; 16],
}

/// `struct RTCHit16`.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
struct RtcHit16 {
    ng_x: [f32; 16],
    ng_y: [f32; 16],
    ng_z: [f32; 16],
    u: [f32; 16],
    v: [f32; 16],
    prim_id: [u32; 16],
    geom_id: [u32; 16],
    inst_id: [[u32; 16]; 1],
}

/// `struct RTCRayHit16`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct RtcRayHit16 {
    ray: RtcRay16,
    hit: RtcHit16,
}

/// `struct RTCIntersectContext` for `RTC_MAX_INSTANCE_LEVEL_COUNT` 1 (no `instStackSize`)
/// and `RTC_MIN_WIDTH` 0 (no `minWidthDistanceFactor`).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct RtcIntersectContext {
    flags: u32,
    filter: Option<unsafe extern "C" fn(*const c_void)>,
    inst_id: [u32; 1],
}

impl RtcIntersectContext {
    /// `rtcInitIntersectContext` (an inline function in the header), with `flags`.
    fn new(flags: u32) -> Self {
        RtcIntersectContext {
            flags,
            filter: None,
            inst_id: [INVALID_GEOMETRY_ID],
        }
    }
}

// The layouts of /usr/include/embree3 3.13.5 on x86-64 (see the module doc).
const _: () = {
    use std::mem::{align_of, offset_of, size_of};
    assert!(size_of::<RtcRay>() == 48 && align_of::<RtcRay>() == 16);
    assert!(size_of::<RtcHit>() == 32 && align_of::<RtcHit>() == 16);
    assert!(offset_of!(RtcHit, u) == 12 && offset_of!(RtcHit, prim_id) == 20);
    assert!(offset_of!(RtcHit, geom_id) == 24 && offset_of!(RtcHit, inst_id) == 28);
    assert!(size_of::<RtcRayHit>() == 80 && offset_of!(RtcRayHit, hit) == 48);
    assert!(size_of::<RtcRay16>() == 768 && align_of::<RtcRay16>() == 64);
    assert!(size_of::<RtcRayHit16>() == 1280 && offset_of!(RtcRayHit16, hit) == 768);
    assert!(offset_of!(RtcRay16, tfar) == 512);
    assert!(offset_of!(RtcRayHit16, hit) + offset_of!(RtcHit16, geom_id) == 1152);
    assert!(size_of::<RtcIntersectContext>() == 24);
    assert!(offset_of!(RtcIntersectContext, filter) == 8);
    assert!(offset_of!(RtcIntersectContext, inst_id) == 16);
};

#[cfg(unix)]
unsafe extern "C" {
    // glibc (2.34 and later in libc itself; before, in libdl, which Rust's std links anyway).
    fn dlopen(filename: *const c_char, flag: c_int) -> *mut c_void;
    fn dlsym(handle: *mut c_void, symbol: *const c_char) -> *mut c_void;
    fn dlerror() -> *mut c_char;
}

#[cfg(unix)]
const RTLD_NOW: c_int = 2;

/// The entry points: declared once, as a struct of function pointers and its loader.
macro_rules! api {
    ($($field:ident = $name:literal: fn($($arg:ty),*) $(-> $ret:ty)?;)*) => {
        /// The entry points, as read from the library.
        struct Api {
            $($field: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }

        impl Api {
            /// Looks every entry point up in `lib`, a live handle from dlopen.
            #[cfg(unix)]
            fn load(lib: *mut c_void) -> Result<Api, LoadError> {
                Ok(Api {
                    $($field: {
                        // SAFETY: `lib` is a live handle from dlopen (the caller's) and the
                        // name a NUL-terminated literal.
                        let p = unsafe { dlsym(lib, concat!($name, "\0").as_ptr().cast()) };
                        if p.is_null() {
                            return Err(LoadError::Unusable(format!(
                                "{} not found in the library",
                                $name
                            )));
                        }
                        // SAFETY: `p` is the address of the C function `$name`, whose prototype
                        // in /usr/include/embree3 (3.13.5) this type declares (arguments and
                        // result of the same sizes and passing classes; C enums are 32-bit).
                        unsafe {
                            std::mem::transmute::<
                                *mut c_void,
                                unsafe extern "C" fn($($arg),*) $(-> $ret)?,
                            >(p)
                        }
                    },)*
                })
            }
        }
    };
}

api! {
    new_device = "rtcNewDevice": fn(*const c_char) -> Device;
    release_device = "rtcReleaseDevice": fn(Device);
    get_device_error = "rtcGetDeviceError": fn(Device) -> u32;
    get_device_property = "rtcGetDeviceProperty": fn(Device, u32) -> isize;
    new_scene = "rtcNewScene": fn(Device) -> Scene;
    set_scene_flags = "rtcSetSceneFlags": fn(Scene, u32);
    set_scene_build_quality = "rtcSetSceneBuildQuality": fn(Scene, u32);
    new_geometry = "rtcNewGeometry": fn(Device, u32) -> Geometry;
    set_new_geometry_buffer = "rtcSetNewGeometryBuffer":
        fn(Geometry, u32, u32, u32, usize, usize) -> *mut c_void;
    commit_geometry = "rtcCommitGeometry": fn(Geometry);
    attach_geometry = "rtcAttachGeometry": fn(Scene, Geometry) -> u32;
    release_geometry = "rtcReleaseGeometry": fn(Geometry);
    commit_scene = "rtcCommitScene": fn(Scene);
    release_scene = "rtcReleaseScene": fn(Scene);
    intersect1 = "rtcIntersect1": fn(Scene, *mut RtcIntersectContext, *mut RtcRayHit);
    occluded1 = "rtcOccluded1": fn(Scene, *mut RtcIntersectContext, *mut RtcRay);
    intersect16 = "rtcIntersect16":
        fn(*const c_int, Scene, *mut RtcIntersectContext, *mut RtcRayHit16);
    occluded16 = "rtcOccluded16": fn(*const c_int, Scene, *mut RtcIntersectContext, *mut RtcRay16);
}

/// Why Embree is not there.
#[derive(Debug)]
pub enum LoadError {
    /// `KDRAY_NO_EMBREE` is set.
    Disabled,
    /// No library could be opened (dlerror's messages).
    NotFound(String),
    /// The library opened but an entry point or the device is missing.
    Unusable(String),
}

/// A loaded Embree 3 and one device (`rtcNewDevice(NULL)`: its own ISA choice and build
/// threads). The library stays loaded for the life of the process (never `dlclose`d: its
/// tasking threads may outlive the device).
pub struct Embree {
    api: Api,
    device: Device,
}

// SAFETY: Embree's device is thread-safe (the API may be called from any thread); the struct
// holds only the device handle and function pointers, which are never written after `load`.
unsafe impl Send for Embree {}
// SAFETY: as above; the benches only read `api` and pass `device` to thread-safe calls.
unsafe impl Sync for Embree {}

impl Embree {
    /// Loads Embree 3 and makes a device, or says why not: `KDRAY_NO_EMBREE=1`, no library
    /// (`KDRAY_EMBREE_LIB`, else the two names of the module doc), a missing entry point or a
    /// device that cannot be made.
    pub fn load() -> Result<Embree, LoadError> {
        if std::env::var_os("KDRAY_NO_EMBREE").is_some_and(|v| v != "0" && !v.is_empty()) {
            return Err(LoadError::Disabled);
        }
        match std::env::var("KDRAY_EMBREE_LIB") {
            Ok(path) if !path.is_empty() => Self::load_from(&[&path]),
            _ => Self::load_from(&["libembree3.so.3", "libembree3.so"]),
        }
    }

    #[cfg(not(unix))]
    fn load_from(_names: &[&str]) -> Result<Embree, LoadError> {
        Err(LoadError::NotFound(
            "run-time loading is implemented for Unix only".into(),
        ))
    }

    #[cfg(unix)]
    fn load_from(names: &[&str]) -> Result<Embree, LoadError> {
        let mut errors = Vec::new();
        let mut lib = std::ptr::null_mut();
        for name in names {
            let c = std::ffi::CString::new(*name).unwrap();
            // SAFETY: `c` is a NUL-terminated string alive across the call; dlopen has no other
            // precondition. Loading runs Embree's (and TBB's) initialisers, which are safe to run.
            lib = unsafe { dlopen(c.as_ptr(), RTLD_NOW) };
            if !lib.is_null() {
                break;
            }
            // SAFETY: dlerror returns NULL or a NUL-terminated string valid until the next dl
            // call on this thread; it is copied at once.
            let e = unsafe { dlerror() };
            errors.push(if e.is_null() {
                format!("{name}: not loaded")
            } else {
                // SAFETY: non-NULL, NUL-terminated (see above).
                unsafe { CStr::from_ptr(e) }.to_string_lossy().into_owned()
            });
        }
        if lib.is_null() {
            return Err(LoadError::NotFound(errors.join("; ")));
        }
        let api = Api::load(lib)?;
        // SAFETY: a NULL configuration string asks for the defaults.
        let device = unsafe { (api.new_device)(std::ptr::null()) };
        if device.is_null() {
            // SAFETY: NULL asks for the error of the failed device creation.
            let code = unsafe { (api.get_device_error)(std::ptr::null_mut()) };
            return Err(LoadError::Unusable(format!(
                "rtcNewDevice failed (RTCError {code})"
            )));
        }
        Ok(Embree { api, device })
    }

    fn property(&self, p: u32) -> isize {
        // SAFETY: a live device and a property the header defines.
        unsafe { (self.api.get_device_property)(self.device, p) }
    }

    /// "3.13.5".
    pub fn version(&self) -> String {
        let v = self.property(DEVICE_PROPERTY_VERSION);
        format!("{}.{}.{}", v / 10000, v / 100 % 100, v % 100)
    }

    /// The kernel width Embree runs at on this CPU, as kdray names its ISAs: 16-wide packets
    /// native means AVX-512; 8-wide, AVX2 where the CPU has it (else AVX); else SSE.
    pub fn isa(&self) -> &'static str {
        if self.property(DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED) != 0 {
            "avx512"
        } else if self.property(DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED) != 0 {
            if has_avx2() { "avx2" } else { "avx" }
        } else {
            "sse"
        }
    }

    fn check(&self, what: &str) {
        // SAFETY: a live device.
        let code = unsafe { (self.api.get_device_error)(self.device) };
        assert!(code == 0, "Embree: {what} failed (RTCError {code})");
    }

    /// A committed scene of `meshes` (one triangle geometry each, ids in order): scene flags
    /// `flags` (0 for the default, or [`SCENE_FLAG_ROBUST`]), build quality `quality`.
    pub fn scene(&self, meshes: &[Mesh], flags: u32, quality: u32) -> EmbreeScene<'_> {
        let a = &self.api;
        // SAFETY: a live device; the scene handle is owned by the returned EmbreeScene.
        let scene = unsafe { (a.new_scene)(self.device) };
        assert!(!scene.is_null(), "rtcNewScene failed");
        // SAFETY: a new scene; flags and quality are values the header defines.
        unsafe {
            (a.set_scene_flags)(scene, flags);
            (a.set_scene_build_quality)(scene, quality);
        }
        for m in meshes {
            let (v, t) = (m.vertices().unwrap(), m.triangles().unwrap());
            // SAFETY: a live device and the triangle geometry type.
            let g = unsafe { (a.new_geometry)(self.device, GEOMETRY_TYPE_TRIANGLE) };
            assert!(!g.is_null(), "rtcNewGeometry failed");
            // SAFETY: rtcSetNewGeometryBuffer returns a buffer of `count * stride` bytes (it
            // pads the vertex buffer for its 16-byte loads itself), 16-byte aligned, owned by
            // the geometry; `[f32; 3]` and `[u32; 3]` are 12 bytes with alignment 4, so the
            // copies write exactly that many bytes. Embree reads them at commit.
            unsafe {
                let vb = (a.set_new_geometry_buffer)(
                    g,
                    BUFFER_TYPE_VERTEX,
                    0,
                    FORMAT_FLOAT3,
                    12,
                    v.len(),
                );
                let ib =
                    (a.set_new_geometry_buffer)(g, BUFFER_TYPE_INDEX, 0, FORMAT_UINT3, 12, t.len());
                assert!(
                    !vb.is_null() && !ib.is_null(),
                    "rtcSetNewGeometryBuffer failed"
                );
                std::ptr::copy_nonoverlapping(v.as_ptr(), vb.cast::<[f32; 3]>(), v.len());
                std::ptr::copy_nonoverlapping(t.as_ptr(), ib.cast::<[u32; 3]>(), t.len());
                (a.commit_geometry)(g);
                (a.attach_geometry)(scene, g);
                // The scene holds its own reference.
                (a.release_geometry)(g);
            }
        }
        // SAFETY: a scene whose geometries are committed; commit builds it (on Embree's threads).
        unsafe { (a.commit_scene)(scene) };
        self.check("rtcCommitScene");
        EmbreeScene {
            embree: self,
            scene,
        }
    }
}

impl Drop for Embree {
    fn drop(&mut self) {
        // SAFETY: every EmbreeScene borrows `self`, so none outlives the device.
        unsafe { (self.api.release_device)(self.device) };
    }
}

fn has_avx2() -> bool {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
    false
}

/// A committed Embree scene, traced through kdray's ray and hit types.
pub struct EmbreeScene<'a> {
    embree: &'a Embree,
    scene: Scene,
}

// SAFETY: a committed scene may be traced from any number of threads at once (Embree's
// contract for rtcIntersect*/rtcOccluded*); it is released only in Drop, with `&mut self`.
unsafe impl Send for EmbreeScene<'_> {}
// SAFETY: as above.
unsafe impl Sync for EmbreeScene<'_> {}

impl Drop for EmbreeScene<'_> {
    fn drop(&mut self) {
        // SAFETY: the scene handle from rtcNewScene, released once.
        unsafe { (self.embree.api.release_scene)(self.scene) };
    }
}

fn rtc_ray(r: &Ray) -> RtcRay {
    RtcRay {
        org: r.org,
        tnear: r.tnear,
        dir: r.dir,
        time: 0.0,
        tfar: r.tfar,
        mask: u32::MAX,
        id: 0,
        flags: 0,
    }
}

/// A ray for an inactive lane: finite (Debian's Embree aborts on NaN), never traced.
const IDLE: Ray = Ray {
    org: [0.0; 3],
    tnear: 0.0,
    dir: [0.0, 0.0, 1.0],
    tfar: 0.0,
};

fn rtc_ray16(valid: &[bool; 16], rays: &[Ray; 16]) -> RtcRay16 {
    let mut p = RtcRay16 {
        org_x: [0.0; 16],
        org_y: [0.0; 16],
        org_z: [0.0; 16],
        tnear: [0.0; 16],
        dir_x: [0.0; 16],
        dir_y: [0.0; 16],
        dir_z: [0.0; 16],
        time: [0.0; 16],
        tfar: [0.0; 16],
        mask: [u32::MAX; 16],
        id: std::array::from_fn(|i| i as u32),
        flags: [0; 16],
    };
    for i in 0..16 {
        let r = if valid[i] { &rays[i] } else { &IDLE };
        p.org_x[i] = r.org[0];
        p.org_y[i] = r.org[1];
        p.org_z[i] = r.org[2];
        p.tnear[i] = r.tnear;
        p.dir_x[i] = r.dir[0];
        p.dir_y[i] = r.dir[1];
        p.dir_z[i] = r.dir[2];
        p.tfar[i] = r.tfar;
    }
    p
}

fn mask16(valid: &[bool; 16]) -> [c_int; 16] {
    valid.map(|v| if v { -1 } else { 0 })
}

impl EmbreeScene<'_> {
    /// `rtcIntersect1` (incoherent context, as `rtcInitIntersectContext` sets).
    pub fn intersect1(&self, r: &Ray) -> Hit {
        let mut rh = RtcRayHit {
            ray: rtc_ray(r),
            hit: RtcHit {
                geom_id: INVALID_GEOMETRY_ID,
                prim_id: INVALID_GEOMETRY_ID,
                inst_id: [INVALID_GEOMETRY_ID],
                ..RtcHit::default()
            },
        };
        let mut ctx = RtcIntersectContext::new(INTERSECT_CONTEXT_FLAG_INCOHERENT);
        // SAFETY: a committed scene; `ctx` and `rh` are initialised, aligned as the header
        // says (asserted above) and live across the call.
        unsafe { (self.embree.api.intersect1)(self.scene, &mut ctx, &mut rh) };
        if rh.hit.geom_id == INVALID_GEOMETRY_ID {
            return Hit::MISS;
        }
        Hit {
            t: rh.ray.tfar,
            u: rh.hit.u,
            v: rh.hit.v,
            ng: rh.hit.ng,
            prim_id: rh.hit.prim_id,
            geom_id: rh.hit.geom_id,
            inst_id: kdray::INVALID_ID,
        }
    }

    /// `rtcOccluded1`: whether anything is hit in the ray's interval.
    pub fn occluded1(&self, r: &Ray) -> bool {
        let mut ray = rtc_ray(r);
        let mut ctx = RtcIntersectContext::new(INTERSECT_CONTEXT_FLAG_INCOHERENT);
        // SAFETY: as in intersect1.
        unsafe { (self.embree.api.occluded1)(self.scene, &mut ctx, &mut ray) };
        // Embree sets tfar to -inf on an occlusion.
        ray.tfar == f32::NEG_INFINITY
    }

    /// `rtcIntersect16` over the lanes `valid`; `coherent` sets
    /// `RTC_INTERSECT_CONTEXT_FLAG_COHERENT` (primary rays of a tile, as benches/embree.sh).
    pub fn intersect16(&self, valid: &[bool; 16], rays: &[Ray; 16], coherent: bool) -> [Hit; 16] {
        let mut rh = RtcRayHit16 {
            ray: rtc_ray16(valid, rays),
            hit: RtcHit16 {
                ng_x: [0.0; 16],
                ng_y: [0.0; 16],
                ng_z: [0.0; 16],
                u: [0.0; 16],
                v: [0.0; 16],
                prim_id: [INVALID_GEOMETRY_ID; 16],
                geom_id: [INVALID_GEOMETRY_ID; 16],
                inst_id: [[INVALID_GEOMETRY_ID; 16]],
            },
        };
        let m = mask16(valid);
        let mut ctx = RtcIntersectContext::new(if coherent {
            INTERSECT_CONTEXT_FLAG_COHERENT
        } else {
            INTERSECT_CONTEXT_FLAG_INCOHERENT
        });
        // SAFETY: a committed scene; the valid mask (16 ints, -1 active) and the 64-byte
        // aligned ray-hit packet are initialised and live across the call.
        unsafe { (self.embree.api.intersect16)(m.as_ptr(), self.scene, &mut ctx, &mut rh) };
        std::array::from_fn(|i| {
            if !valid[i] || rh.hit.geom_id[i] == INVALID_GEOMETRY_ID {
                return Hit::MISS;
            }
            Hit {
                t: rh.ray.tfar[i],
                u: rh.hit.u[i],
                v: rh.hit.v[i],
                ng: [rh.hit.ng_x[i], rh.hit.ng_y[i], rh.hit.ng_z[i]],
                prim_id: rh.hit.prim_id[i],
                geom_id: rh.hit.geom_id[i],
                inst_id: kdray::INVALID_ID,
            }
        })
    }

    /// `rtcOccluded16` over the lanes `valid` (incoherent context: shadow rays).
    pub fn occluded16(&self, valid: &[bool; 16], rays: &[Ray; 16]) -> [bool; 16] {
        let mut p = rtc_ray16(valid, rays);
        let m = mask16(valid);
        let mut ctx = RtcIntersectContext::new(INTERSECT_CONTEXT_FLAG_INCOHERENT);
        // SAFETY: as in intersect16.
        unsafe { (self.embree.api.occluded16)(m.as_ptr(), self.scene, &mut ctx, &mut p) };
        std::array::from_fn(|i| valid[i] && p.tfar[i] == f32::NEG_INFINITY)
    }
}
