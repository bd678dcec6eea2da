//! The C ABI, contract v4 (`docs/c-api.md`): a thin shell over the safe API in
//! [`crate::scene`]. `include/kdray.h` is generated from this module (and the ray/hit types of
//! [`crate::ray`], which are shared with the safe API as they are) by cbindgen; `tests/header.rs`
//! keeps the committed header in step with it.
//!
//! Every entry point checks its pointers, catches panics, and records a thread-local message
//! (`guard.rs`); mesh and option validation stays in the safe API.

mod api;
mod buffers;
mod guard;

pub use api::*;

use crate::ray::{Hit, HitPacket16, Ray, RayPacket16};
use std::ffi::c_void;

/// Version of the library (and of this header): major part.
pub const KDR_VERSION_MAJOR: u32 = 0;
/// Version of the library (and of this header): minor part.
pub const KDR_VERSION_MINOR: u32 = 3;
/// Version of the library (and of this header): patch part.
pub const KDR_VERSION_PATCH: u32 = 0;

/// The version of the C contract this header implements: 5 is contract v1 with the additions
/// `docs/c-api.md` lists; `KdrHit` / `KdrHitPacket16` grew by `inst_id` in v2, and in v3
/// `KdrBuildOptions` and `KdrSceneInfo` start with a `size` field, so that from v3 on they grow
/// at the end without breaking code compiled against an older header. In v4 the instanced
/// scene's masks and filters apply inside its instances, and `KdrCandidate` grew at its end by
/// `inst_id` (the instance a candidate is seen in): code compiled against a v3 header runs
/// unchanged. v5 adds `KDR_BUILD_QUALITY_REFIT` (a v4 library refuses it as an unknown
/// quality). Code compiled against a v1 or v2 header must be recompiled.
pub const KDR_CONTRACT_VERSION: u32 = 5;

/// `KdrBuildOptions.structures` bit: the SAH kd-tree, which 16-ray packets walk.
pub const KDR_STRUCTURE_KD_TREE: u32 = 1u32;
/// `KdrBuildOptions.structures` bit: the wide BVH, which single rays walk (and the rays packets
/// and streams trace one by one).
pub const KDR_STRUCTURE_WIDE_BVH: u32 = 2u32;

/// `geom_id` / `prim_id` of a miss.
pub const KDR_INVALID_ID: u32 = 0xFFFF_FFFFu32;

/// Trace flag: default behaviour.
pub const KDR_TRACE_DEFAULT: u32 = 0u32;
/// Trace flag: inverse mailboxing off. It is off by default (see `KDR_TRACE_MAILBOX`); the flag
/// keeps its contract meaning and wins over `KDR_TRACE_MAILBOX`.
pub const KDR_TRACE_NO_MAILBOX: u32 = 1u32;
/// Trace flag: inverse mailboxing on (an addition to the contract). Off by default: on this
/// library's trees it saves few packet-triangle tests and costs more time than they do (the
/// README's figures). Results are the same bit for bit either way.
pub const KDR_TRACE_MAILBOX: u32 = 2u32;

// cbindgen cannot evaluate paths, so the constants above are literals; these keep them equal to
// the safe API's.
const _: () = assert!(KDR_INVALID_ID == crate::ray::INVALID_ID);
const _: () = assert!(KDR_TRACE_DEFAULT == crate::ray::flags::DEFAULT);
const _: () = assert!(KDR_TRACE_NO_MAILBOX == crate::ray::flags::NO_MAILBOX);
const _: () = assert!(KDR_TRACE_MAILBOX == crate::ray::flags::MAILBOX);
const _: () = assert!(KDR_STRUCTURE_KD_TREE == crate::scene::StructureSet::KD_TREE.bits());
const _: () = assert!(KDR_STRUCTURE_WIDE_BVH == crate::scene::StructureSet::WIDE_BVH.bits());

// The sizes the C tests check (`c_tests/test_api.c`): no padding in `TraceArgs`; `Candidate`'s
// fields end at 60 bytes (v4's `inst_id` after the 56 of v3), padded to its 8-byte alignment.
const _: () = assert!(std::mem::size_of::<crate::ray::TraceArgs>() == 8);
const _: () = assert!(std::mem::size_of::<crate::ray::Candidate>() == 64);
// The limit documented on `KdrBuildOptions.threads`.
const _: () = assert!(crate::scene::MAX_BUILD_THREADS == 1024);

/// Result of every fallible call. On anything but `KDR_OK`, `kdr_last_error_message()` says
/// what went wrong and names the argument or element at fault; the call changed nothing.
#[repr(C)]
#[allow(non_camel_case_types)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KdrStatus {
    /// Success.
    KDR_OK = 0,
    /// A required pointer argument was NULL.
    KDR_ERROR_NULL_POINTER = 1,
    /// A count, stride, flag or option value is out of its domain (or a pointer is misaligned).
    KDR_ERROR_INVALID_ARGUMENT = 2,
    /// Mesh data is malformed: an out-of-range index, too many triangles, ...
    KDR_ERROR_INVALID_GEOMETRY = 3,
    /// The call is not valid in the scene's state: tracing (or querying) an unbuilt scene.
    KDR_ERROR_INVALID_STATE = 4,
    /// An allocation failed; nothing was changed.
    KDR_ERROR_OUT_OF_MEMORY = 5,
    /// A file cannot be opened or read.
    KDR_ERROR_IO = 6,
    /// A file is not valid Wavefront OBJ (the message names the line and what was expected),
    /// or holds no triangle that can be hit.
    KDR_ERROR_PARSE = 7,
    /// A bug in kdray: a panic was caught at the boundary. The message carries the panic's.
    KDR_ERROR_INTERNAL = 8,
}

/// The ray/triangle test a scene is built for (`KdrBuildOptions.intersector`). A value outside
/// this list is rejected with `KDR_ERROR_INVALID_ARGUMENT`. All four trace every path (single,
/// packet, stream) on every ISA; `bytes_triangles` reports what each stores (48 bytes per
/// triangle for the two TriAccel tests, 44 for the others, and the blocks' unused records). The axis-aligned path applies to
/// `KDR_INTERSECTOR_TRIACCEL_PLUECKER` only.
#[repr(C)]
#[allow(non_camel_case_types)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KdrIntersector {
    /// The paper's TriAccel test (Plücker/barycentric hybrid): the default.
    KDR_INTERSECTOR_TRIACCEL_PLUECKER = 0,
    /// Woop, Benthin and Wald 2013: no ray passes through a shared edge or vertex of a closed
    /// mesh (single, packet and stream), at the cost of a per-ray shear and 44-byte records.
    KDR_INTERSECTOR_WATERTIGHT = 1,
    /// Möller and Trumbore 1997, no epsilon (only a zero determinant is refused).
    KDR_INTERSECTOR_MOLLER_TRUMBORE = 2,
    /// Wald 2004's projection test on its own 48-byte TriAccel (distance test first).
    KDR_INTERSECTOR_TRIACCEL_PROJECTION = 3,
}

// C code may store any value in an enum-typed field; the library reads `intersector` as these 4
// bytes and validates them (see `RawBuildOptions`).
const _: () = assert!(std::mem::size_of::<KdrIntersector>() == 4);

/// `KdrIntersector` is written out for cbindgen (which does not expand macros); this checks it
/// against the table (`crate::kernels::intersector`) row by row: every row's C enumerator
/// exists with the row's value, and the conversion covers every row. `tests/intersectors.rs`
/// checks the other direction (no C enumerator without a row) in the header.
macro_rules! kdr_intersector_from_table {
    (() $($(#[$doc:meta])* $v:ident = $n:literal, $c:ident, $r:ty;)*) => {
        $(const _: () = assert!(KdrIntersector::$c as u32 == $n);)*

        impl From<crate::scene::Intersector> for KdrIntersector {
            fn from(k: crate::scene::Intersector) -> KdrIntersector {
                match k {
                    $(crate::scene::Intersector::$v => KdrIntersector::$c,)*
                }
            }
        }
    };
}
crate::kernels::intersector::intersectors!(kdr_intersector_from_table!());

/// Which kd-tree build (`KdrBuildOptions.quality`, an addition to the contract). Both make the
/// same kind of tree, which every path and intersector traces, and both are bounded on any input
/// (at most 12 references per triangle); REFIT (contract v5) keeps the shape of the build
/// before. A value outside this list is rejected with `KDR_ERROR_INVALID_ARGUMENT`. The environment
/// variable `KDRAY_BUILD_QUALITY=high|fast|refit` changes the default that
/// `kdr_build_options_init` (and NULL options) give.
#[repr(C)]
#[allow(non_camel_case_types)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KdrBuildQuality {
    /// The SAH build with perfect splits: the exact algorithm (sorted events, every candidate
    /// plane) in every node of at most 1,024 triangles, binned above them (parallel from the
    /// root; trees within 1% of the exact algorithm's SAH cost): the best trees. The default.
    KDR_BUILD_QUALITY_HIGH = 0,
    /// A binned SAH build, parallel from the root, for scenes rebuilt every frame: several
    /// times faster to build, its trees trace a little slower.
    KDR_BUILD_QUALITY_FAST = 1,
    /// (Contract v5.) After `kdr_scene_update_vertices`: the wide BVH of the build before
    /// refit (its boxes made again over the moved triangles, its shape kept) and the kd-tree,
    /// where the scene has one, built again as FAST: faster than a FAST build, several times
    /// with the wide BVH alone. The refit tree traces slower the further the triangles moved,
    /// so build afresh now and then.
    /// Where there is nothing to refit (no build before; meshes or instances added since; other
    /// intersector or structures; no wide BVH; a triangle that could be hit and no longer can,
    /// or the other way round) the build is a FAST one, which `KdrSceneInfo.quality` then says.
    /// The hits are those of any build.
    KDR_BUILD_QUALITY_REFIT = 2,
}

const _: () = assert!(std::mem::size_of::<KdrBuildQuality>() == 4);

/// How to build a scene. Fill with `kdr_build_options_init`, then change what you need.
///
/// Extensible (contract v3): later versions add fields at the end only, and `size` says which
/// layout a caller has. `kdr_scene_build` reads the first `size` bytes; fields past them take
/// their defaults, and bytes past the fields this library knows must be zero (a caller compiled
/// against a newer header asking for something this library cannot do is refused, not ignored).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct KdrBuildOptions {
    /// `sizeof(KdrBuildOptions)` as the caller's header declares it: set by
    /// `kdr_build_options_init`; at least 56 (the v3 layout), a multiple of 8, at most 1024.
    pub size: u32,
    /// The ray/triangle test (default `KDR_INTERSECTOR_TRIACCEL_PLUECKER`).
    pub intersector: KdrIntersector,
    /// 1 = special-case axis-aligned triangles (default), 0 = off; other values are rejected.
    pub axis_aligned_path: u32,
    /// Build threads; 0 = all cores (default); at most 1024.
    pub threads: u32,
    /// SAH cost of one traversal step, relative to `intersection_cost`; finite and > 0.
    pub traversal_cost: f32,
    /// SAH cost of one ray/triangle test; finite and > 0. Both costs default to the library's
    /// tuned values (see `kdr_build_options_init`).
    pub intersection_cost: f32,
    /// Deepest kd-tree leaf, at most 64; 0 = library default for the scene's size (default 0).
    pub max_depth: u32,
    /// A node with more triangles than this is split even where the cost model would stop;
    /// 0 = library default (which `kdr_build_options_init` fills in).
    pub max_leaf_size: u32,
    /// Which kd-tree build (an addition; default `KDR_BUILD_QUALITY_HIGH`, see
    /// `KdrBuildQuality`).
    pub quality: KdrBuildQuality,
    /// Which structures to build (contract v3): `KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH`
    /// (the default: packets walk the kd-tree, single rays the wide BVH), or either alone, to
    /// save its memory and build time. Every trace call serves a scene of either structure with
    /// the same hits: without the wide BVH single rays walk the kd-tree; without the kd-tree
    /// packets are traced lane by lane through the wide BVH. 0 or another bit is rejected.
    pub structures: u32,
    /// May be NULL. Called during `kdr_scene_build` from the thread that called it, with a
    /// fraction that only grows and ends at exactly 1.
    pub progress: Option<unsafe extern "C" fn(user: *mut c_void, fraction: f32)>,
    /// Passed to `progress` as is.
    pub progress_user: *mut c_void,
}

/// Figures of a built scene (`kdr_scene_get_info`). Extensible as `KdrBuildOptions` is: later
/// versions add fields at the end, and `kdr_scene_get_info` fills as many bytes as the caller's
/// header declares (zeroing any it does not know), setting `size` to the bytes it filled in.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KdrSceneInfo {
    /// Bytes of this struct the library filled in (contract v3).
    pub size: u32,
    /// The structures the scene holds: `KDR_STRUCTURE_*` bits (contract v3).
    pub structures: u32,
    /// Triangles as added, including invalid ones.
    pub triangles: u64,
    /// Degenerate or non-finite triangles: kept in the id space, never hit.
    pub invalid_triangles: u64,
    /// Triangles in a plane normal to an axis (the kernel's cheaper path).
    pub axis_aligned_triangles: u64,
    /// kd-tree nodes, inner and leaves (0 without a kd-tree).
    pub nodes: u64,
    /// kd-tree leaves.
    pub leaves: u64,
    /// Triangle slots in kd-tree leaves (a triangle straddling a split counts once per leaf).
    pub references: u64,
    /// Depth of the deepest kd-tree leaf.
    pub max_depth: u32,
    /// The `KdrIntersector` the scene was built for.
    pub intersector: u32,
    /// Bytes of the per-triangle records: 48 per valid triangle for the two TriAccel tests, 44
    /// for WATERTIGHT and MOLLER_TRUMBORE, and the unused records of blocks: with the wide BVH,
    /// TRIACCEL_PLUECKER's records are stored in blocks of four that single rays test at once,
    /// each leaf starting a block (a few percent more), and every array is rounded up to 16 bytes.
    pub bytes_triangles: u64,
    /// Bytes of the nodes: the kd-tree's, the wide BVH's and the instances' hierarchy's.
    pub bytes_nodes: u64,
    /// Bytes of the kd-tree leaves' triangle references.
    pub bytes_references: u64,
    /// All memory the scene holds: the above plus its copies of the meshes.
    pub bytes_total: u64,
    /// Wall-clock time of the last `kdr_scene_build`.
    pub build_seconds: f64,
    /// SAH cost of the kd-tree (0 without one).
    pub sah_cost: f32,
    /// The `KdrBuildQuality` the scene was built with (an addition): HIGH or FAST, or REFIT
    /// (contract v5) where the build refit the one before (a REFIT with nothing to refit says
    /// FAST).
    pub quality: u32,
    /// Instances (`kdr_scene_add_instance`, an addition of contract v2); the instanced scenes'
    /// memory is not counted in this scene's bytes (it is shared), the instances' records and
    /// the hierarchy over them are (in `bytes_nodes`).
    pub instances: u64,
    /// Bytes of the kd-tree: its nodes and references (contract v3; 0 without one).
    pub bytes_kd_tree: u64,
    /// Bytes of the wide BVH's nodes (contract v3; 0 without one).
    pub bytes_wide_bvh: u64,
}

impl From<crate::scene::SceneInfo> for KdrSceneInfo {
    /// Field by field; the destructuring names every field of `SceneInfo`, so one added there
    /// does not compile until it is mapped here (or said to have no C counterpart).
    fn from(i: crate::scene::SceneInfo) -> KdrSceneInfo {
        let crate::scene::SceneInfo {
            triangles,
            invalid_triangles,
            axis_aligned_triangles,
            nodes,
            leaves,
            references,
            max_depth,
            intersector,
            bytes_triangles,
            bytes_nodes,
            bytes_references,
            bytes_total,
            build_seconds,
            sah_cost,
            quality,
            structures,
            bytes_kd_tree,
            bytes_wide_bvh,
            instances,
        } = i;
        KdrSceneInfo {
            size: std::mem::size_of::<KdrSceneInfo>() as u32,
            structures: structures.bits(),
            triangles,
            invalid_triangles,
            axis_aligned_triangles,
            nodes,
            leaves,
            references,
            max_depth,
            intersector: intersector as u32,
            bytes_triangles,
            bytes_nodes,
            bytes_references,
            bytes_total,
            build_seconds,
            sah_cost,
            quality: quality as u32,
            instances,
            bytes_kd_tree,
            bytes_wide_bvh,
        }
    }
}

/// A scene: meshes, and once built, the acceleration structure over them. Opaque; create with
/// `kdr_scene_create`, free with `kdr_scene_destroy`.
#[derive(Debug, Default)]
pub struct KdrScene {
    scene: crate::scene::Scene,
    /// Set while `kdr_scene_build` runs, so that calls from its progress callback are refused
    /// instead of aliasing the scene it is changing.
    building: std::sync::atomic::AtomicBool,
}

// The contract lets any number of threads trace one built scene through a shared pointer, and
// lets a scene move between threads: the handle must stay `Sync + Send` whatever the safe API
// grows (a cache in a `Cell` would break it silently behind the raw pointers).
const _: fn() = || {
    fn shareable<T: Sync + Send>() {}
    shareable::<KdrScene>();
};

/// `KdrBuildOptions` as its bytes may be: `intersector` and `quality` as plain integers, so that
/// a value outside the enum never becomes a Rust enum (which would be undefined behaviour).
#[repr(C)]
#[derive(Clone, Copy)]
struct RawBuildOptions {
    size: u32,
    intersector: u32,
    axis_aligned_path: u32,
    threads: u32,
    traversal_cost: f32,
    intersection_cost: f32,
    max_depth: u32,
    max_leaf_size: u32,
    quality: u32,
    structures: u32,
    progress: Option<unsafe extern "C" fn(user: *mut c_void, fraction: f32)>,
    progress_user: *mut c_void,
}

const _: () = {
    use std::mem::{align_of, offset_of, size_of};
    assert!(size_of::<RawBuildOptions>() == size_of::<KdrBuildOptions>());
    assert!(align_of::<RawBuildOptions>() == align_of::<KdrBuildOptions>());
    assert!(offset_of!(RawBuildOptions, intersector) == offset_of!(KdrBuildOptions, intersector));
    assert!(offset_of!(RawBuildOptions, quality) == offset_of!(KdrBuildOptions, quality));
    assert!(offset_of!(RawBuildOptions, structures) == offset_of!(KdrBuildOptions, structures));
    assert!(offset_of!(RawBuildOptions, progress) == offset_of!(KdrBuildOptions, progress));
    assert!(
        offset_of!(RawBuildOptions, progress_user) == offset_of!(KdrBuildOptions, progress_user)
    );
    // `size` first in both extensible structs, where every later layout keeps it.
    assert!(offset_of!(KdrBuildOptions, size) == 0 && offset_of!(KdrSceneInfo, size) == 0);
    // The ray and hit types are passed through as the safe API's, without copying: their C
    // layouts are fixed here.
    assert!(size_of::<Ray>() == 32 && align_of::<Ray>() == 4);
    assert!(size_of::<Hit>() == 36 && align_of::<Hit>() == 4);
    assert!(size_of::<RayPacket16>() == 512 && align_of::<RayPacket16>() == 64);
    assert!(size_of::<HitPacket16>() == 576 && align_of::<HitPacket16>() == 64);
};
