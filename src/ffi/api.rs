//! The entry points, in the contract's order.

use super::buffers::CallerBuffers;
use super::guard::{FilterCall, array, entry, entry_void, last_error_ptr, non_null, overlap};
use super::{KdrBuildOptions, KdrBuildQuality, KdrScene, KdrSceneInfo, KdrStatus, RawBuildOptions};
use crate::error::{Error, ErrorKind, Result};
use crate::geometry::Mesh;
use crate::ray::{Candidate, Hit, HitPacket16, Ray, RayPacket16, TraceArgs};
use crate::scene::{BuildOptions, BuildQuality, Intersector, Scene, StructureSet};
use std::any::Any;
use std::ffi::{CStr, CString, c_char, c_void};
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// The library's version, "MAJOR.MINOR.PATCH" (the `KDR_VERSION_*` constants of the header it was
/// built with). Static; never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn kdr_version_string() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The message of the last failed `KdrStatus`-returning call on this thread, naming the argument
/// or element at fault and prefixed with the function's name; "" if that call succeeded. Valid
/// until the next `KdrStatus`-returning kdray call on this thread. Calls that return no status
/// (this one, `kdr_version_string`, `kdr_isa_name`, `kdr_scene_destroy`) leave it as it is. Never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn kdr_last_error_message() -> *const c_char {
    last_error_ptr()
}

/// The kernel set in use: "avx512", "avx2", "sse4.1" or "scalar". Static; never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn kdr_isa_name() -> *const c_char {
    static NAME: OnceLock<CString> = OnceLock::new();
    NAME.get_or_init(|| CString::new(crate::kernels::isa_name()).unwrap_or_default())
        .as_ptr()
}

/// Fills the `size` bytes at `options` with the library's defaults (the values documented on
/// each field), `options->size` with `size`, and bytes past the fields this library knows with
/// zeros. Called as `kdr_build_options_init(options)`, the header's inline form, which passes
/// `sizeof(KdrBuildOptions)`: the size of the caller's struct, whichever header it was compiled
/// against. A `size` below 56 (the v3 layout), above 1024 or not a multiple of 8 is
/// `KDR_ERROR_INVALID_ARGUMENT`, and NULL `options` is `KDR_ERROR_NULL_POINTER`; both write
/// nothing.
///
/// # Safety
/// `options` is NULL or points to `size` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_build_options_init_sized(
    options: *mut KdrBuildOptions,
    size: usize,
) -> KdrStatus {
    entry("kdr_build_options_init_sized", || {
        non_null(options, "options")?;
        let size = extensible_size(size, OPTIONS_SIZE_V3, "size")?;
        let d = BuildOptions::default();
        let init = KdrBuildOptions {
            size: size as u32,
            intersector: d.intersector.into(),
            axis_aligned_path: d.axis_aligned_path as u32,
            threads: d.threads,
            traversal_cost: d.kd.traversal_cost,
            intersection_cost: d.kd.intersection_cost,
            max_depth: d.kd.max_depth,
            max_leaf_size: d.kd.max_leaf_size,
            quality: match d.quality {
                BuildQuality::High => KdrBuildQuality::KDR_BUILD_QUALITY_HIGH,
                BuildQuality::Fast => KdrBuildQuality::KDR_BUILD_QUALITY_FAST,
                BuildQuality::Refit => KdrBuildQuality::KDR_BUILD_QUALITY_REFIT,
            },
            structures: d.structures.bits(),
            progress: None,
            progress_user: std::ptr::null_mut(),
        };
        // SAFETY: non-null, and `size` bytes writable by the caller's contract.
        unsafe { write_extensible(options, size, &init) };
        Ok(())
    })
}

/// What the header's `kdr_build_options_init` is, for Rust callers of this module.
///
/// # Safety
/// As [`kdr_build_options_init_sized`] with `size_of::<KdrBuildOptions>()`.
pub unsafe fn kdr_build_options_init(options: *mut KdrBuildOptions) -> KdrStatus {
    // SAFETY: the caller's contract.
    unsafe { kdr_build_options_init_sized(options, std::mem::size_of::<KdrBuildOptions>()) }
}

/// The smallest layouts of the extensible structs: their sizes in contract v3, the first with a
/// `size` field. Later layouts only grow.
const OPTIONS_SIZE_V3: usize = 56;
const INFO_SIZE_V3: usize = 136;
const _: () = assert!(std::mem::size_of::<KdrBuildOptions>() == OPTIONS_SIZE_V3);
const _: () = assert!(std::mem::size_of::<KdrSceneInfo>() == INFO_SIZE_V3);

/// The largest `size` an extensible struct may claim: bounds what a garbage size (an options
/// struct never initialised) makes the library read.
const EXTENSIBLE_SIZE_MAX: usize = 1024;

/// `size` checked as the size of a caller's extensible struct whose first layout is `v3` bytes.
fn extensible_size(size: usize, v3: usize, name: &str) -> Result<usize> {
    if size < v3 || size > EXTENSIBLE_SIZE_MAX || !size.is_multiple_of(8) {
        return Err(Error::invalid_argument(format!(
            "{name} {size} is not the size of a struct of contract v3 or later (a multiple of \
             8 from {v3} to {EXTENSIBLE_SIZE_MAX}); the header's kdr_build_options_init and \
             kdr_scene_get_info pass sizeof"
        )));
    }
    Ok(size)
}

/// Writes `value` over the first bytes of the caller's `size`-byte struct at `dst` and zeros
/// the bytes past it (the fields of later layouts this library does not know).
///
/// # Safety
/// `dst` is non-null and writable for `size` bytes.
unsafe fn write_extensible<T: Copy>(dst: *mut T, size: usize, value: &T) {
    let ours = std::mem::size_of::<T>();
    let dst = dst.cast::<u8>();
    // SAFETY: `size` writable bytes at `dst` by the caller's contract; `value` is `ours` bytes
    // and the copy takes at most `size` of them; the two cannot overlap (`value` is the
    // library's).
    unsafe {
        std::ptr::copy_nonoverlapping((value as *const T).cast::<u8>(), dst, ours.min(size));
        if size > ours {
            std::ptr::write_bytes(dst.add(ours), 0, size - ours);
        }
    }
}

/// Creates an empty scene into `*out_scene`. Free it with `kdr_scene_destroy`.
///
/// # Safety
/// `out_scene` is NULL or writable for one pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_create(out_scene: *mut *mut KdrScene) -> KdrStatus {
    entry("kdr_scene_create", || {
        non_null(out_scene, "out_scene")?;
        let scene = Box::into_raw(Box::<KdrScene>::default());
        // SAFETY: non-null and writable by the caller's contract.
        unsafe { out_scene.write_unaligned(scene) };
        Ok(())
    })
}

/// Frees a scene and everything it holds. `kdr_scene_destroy(NULL)` is a no-op. Calling it from
/// the scene's own progress callback is ignored (and sets the last-error message).
///
/// # Safety
/// `scene` is NULL or a scene from `kdr_scene_create` not yet destroyed, not in use by any other
/// call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_destroy(scene: *mut KdrScene) {
    entry_void("kdr_scene_destroy", || {
        if scene.is_null() {
            return Ok(());
        }
        FilterCall::refuse_inside()?;
        // SAFETY: a live scene by the caller's contract; only the flag is borrowed, which a
        // build in progress on this very scene does not hold mutably.
        if unsafe { &(*scene).building }.load(Ordering::Acquire) {
            return Err(Error::new(
                ErrorKind::InvalidState,
                "called from the progress callback of a build of this scene: ignored",
            ));
        }
        // SAFETY: made by `Box::into_raw` in `kdr_scene_create`, and no longer used by the caller.
        drop(unsafe { Box::from_raw(scene) });
        Ok(())
    })
}

fn busy_error() -> Error {
    Error::new(
        ErrorKind::InvalidState,
        "the scene is being built (a call from the progress callback?)",
    )
}

/// The scene behind a handle, for reading.
///
/// # Safety
/// `p` is NULL or a live scene from `kdr_scene_create`.
unsafe fn scene_ref<'a>(p: *const KdrScene) -> Result<&'a Scene> {
    non_null(p, "scene")?;
    // SAFETY: live by the caller's contract. Only the fields are borrowed, each on its own: a
    // build of this scene (reentered from its progress callback) holds `scene` mutably, and
    // the flag tells us so before we borrow it.
    unsafe {
        if (*p).building.load(Ordering::Acquire) {
            return Err(busy_error());
        }
        Ok(&(*p).scene)
    }
}

/// The scene behind a handle, for changing, and its "being built" flag.
///
/// # Safety
/// `p` is NULL or a live scene from `kdr_scene_create`, used by no other call meanwhile (the
/// contract's rule for calls that change a scene).
unsafe fn scene_mut<'a>(p: *mut KdrScene) -> Result<(&'a AtomicBool, &'a mut Scene)> {
    non_null(p, "scene")?;
    FilterCall::refuse_inside()?;
    // SAFETY: as in `scene_ref`; the flag is an atomic, shared, and disjoint from `scene`.
    unsafe {
        let building = &(*p).building;
        if building.load(Ordering::Acquire) {
            return Err(busy_error());
        }
        Ok((building, &mut (*p).scene))
    }
}

/// Adds a triangle mesh; copies the data. `vertices`: `vertex_count` points of 3 floats (x, y, z),
/// `vertex_stride` bytes apart (>= 12 and a multiple of 4; 12 = tightly packed), 4-byte aligned.
/// `indices`: 3 per triangle, each < `vertex_count`, else `KDR_ERROR_INVALID_GEOMETRY`.
/// `vertices` / `indices` may be NULL only if `vertex_count` / `triangle_count` is 0. Triangles
/// with a non-finite vertex or zero area are kept (their index is their `prim_id`) but never hit.
/// On success `*out_geom_id` gets the mesh id (0, 1, 2, ... in call order) and the scene
/// becomes unbuilt until the next `kdr_scene_build`.
///
/// # Safety
/// `scene` is NULL or live; `vertices` is NULL or readable for `(vertex_count - 1) *
/// vertex_stride + 12` bytes; `indices` is NULL or readable for `3 * triangle_count` u32;
/// `out_geom_id` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_add_triangles(
    scene: *mut KdrScene,
    vertices: *const f32,
    vertex_count: usize,
    vertex_stride: usize,
    indices: *const u32,
    triangle_count: usize,
    out_geom_id: *mut u32,
) -> KdrStatus {
    let copy = |a: CallerBuffers| {
        // SAFETY: non-null, aligned and within isize::MAX bytes when non-empty (checked by
        // `add_mesh`); readable for that length by the caller's contract.
        let v = unsafe { slice(a.vertices, a.floats) };
        // SAFETY: as for `v`.
        let i = unsafe { slice(a.indices, 3 * a.triangle_count) };
        Mesh::from_strided(v, a.vertex_count, a.stride, i)
    };
    let args = MeshArgs {
        vertices,
        vertex_count,
        vertex_stride,
        indices,
        triangle_count,
    };
    // SAFETY: the caller's contract.
    unsafe { add_mesh("kdr_scene_add_triangles", scene, args, out_geom_id, copy) }
}

/// Adds a triangle mesh over the caller's arrays, which stay the caller's: kdray reads them
/// where they are (when it builds, and when a hit test decides a ray near an edge from the
/// triangle's corners) and never copies them (an addition to the contract). The arguments and
/// their checks are those of `kdr_scene_add_triangles`; the indices are checked again at each
/// `kdr_scene_build`. The caller keeps both arrays alive, and does not change them while the
/// scene (or one instancing it) may build or trace, until `kdr_scene_destroy` of those scenes.
/// To move the vertices: change them, then `kdr_scene_update_vertices` (with the same array or
/// another), then build.
///
/// # Safety
/// As `kdr_scene_add_triangles`, and the arrays stay readable and unchanged as above: a freed
/// or rewritten array is the caller's bug (undefined behaviour), as with Embree's shared buffers.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_add_shared_triangles(
    scene: *mut KdrScene,
    vertices: *const f32,
    vertex_count: usize,
    vertex_stride: usize,
    indices: *const u32,
    triangle_count: usize,
    out_geom_id: *mut u32,
) -> KdrStatus {
    let args = MeshArgs {
        vertices,
        vertex_count,
        vertex_stride,
        indices,
        triangle_count,
    };
    let share = |a| Mesh::shared(Arc::new(a));
    // SAFETY: the caller's contract.
    unsafe {
        add_mesh(
            "kdr_scene_add_shared_triangles",
            scene,
            args,
            out_geom_id,
            share,
        )
    }
}

/// The arrays of a mesh as the adding calls take them.
struct MeshArgs {
    vertices: *const f32,
    vertex_count: usize,
    vertex_stride: usize,
    indices: *const u32,
    triangle_count: usize,
}

/// What `kdr_scene_add_triangles` and `kdr_scene_add_shared_triangles` do (`function`): the
/// arrays checked ([`mesh_arrays`]), the mesh `make` makes of them added, its id written.
///
/// # Safety
/// As `kdr_scene_add_triangles`.
unsafe fn add_mesh(
    function: &str,
    scene: *mut KdrScene,
    args: MeshArgs,
    out_geom_id: *mut u32,
    make: impl FnOnce(CallerBuffers) -> Result<Mesh>,
) -> KdrStatus {
    entry(function, || {
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        non_null(out_geom_id, "out_geom_id")?;
        let id = s.add_mesh(make(mesh_arrays(args)?)?)?;
        // SAFETY: non-null, writable by the caller's contract.
        unsafe { out_geom_id.write_unaligned(id) };
        Ok(())
    })
}

/// The mesh arrays of `kdr_scene_add_triangles` and `kdr_scene_add_shared_triangles`, checked
/// (stride, counts, NULL, alignment, size) but not read.
fn mesh_arrays(args: MeshArgs) -> Result<CallerBuffers> {
    let MeshArgs {
        vertices,
        vertex_count,
        vertex_stride,
        indices,
        triangle_count,
    } = args;
    let (stride, floats) = strided_vertices(vertex_count, vertex_stride)?;
    let index_count = triangle_count.checked_mul(3).ok_or_else(|| {
        Error::invalid_argument(format!("triangle_count {triangle_count} overflows"))
    })?;
    array(vertices, floats, "vertices")?;
    array(indices, index_count, "indices")?;
    Ok(CallerBuffers {
        vertices,
        vertex_count,
        stride,
        floats,
        indices,
        triangle_count,
    })
}

/// Replaces the vertex positions of mesh `geom_id` in place, for animation (an addition to the
/// contract): `vertex_count` points laid out as `kdr_scene_add_triangles` takes them, exactly as
/// many as the mesh has; its triangles stay. The scene becomes unbuilt until the next
/// `kdr_scene_build`: `KDR_BUILD_QUALITY_REFIT` (contract v5) refits the build before, which the
/// scene keeps until then, and builds fastest (a build of another quality lets the kept one go
/// first; FAST is the fastest of those). An unknown `geom_id` or another
/// vertex count is `KDR_ERROR_INVALID_ARGUMENT`; on any error nothing changes. For a mesh of
/// `kdr_scene_add_shared_triangles` nothing is copied: the mesh reads its vertices from
/// `vertices` from now on (the array it had, whose contents the caller changed, or another,
/// under the same rules), with its indices as they were.
///
/// # Safety
/// `scene` is NULL or live; `vertices` is NULL or readable for `(vertex_count - 1) *
/// vertex_stride + 12` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_update_vertices(
    scene: *mut KdrScene,
    geom_id: u32,
    vertices: *const f32,
    vertex_count: usize,
    vertex_stride: usize,
) -> KdrStatus {
    entry("kdr_scene_update_vertices", || {
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        let (stride, floats) = strided_vertices(vertex_count, vertex_stride)?;
        array(vertices, floats, "vertices")?;
        let shared = s
            .meshes()
            .get(geom_id as usize)
            .and_then(|m| m.shared_buffers());
        if let Some(b) = shared {
            // The mesh reads the caller's arrays: it now reads these vertices (the same
            // array changed, or another) with the indices it had.
            let Some(b) = (b.as_ref() as &dyn Any).downcast_ref::<CallerBuffers>() else {
                return Err(Error::invalid_argument(format!(
                    "mesh {geom_id} reads buffers given through the Rust API"
                )));
            };
            let moved = CallerBuffers {
                vertices,
                vertex_count,
                stride,
                floats,
                indices: b.indices,
                triangle_count: b.triangle_count,
            };
            return s.set_shared_buffers(geom_id, Arc::new(moved));
        }
        // SAFETY: non-null, aligned and within isize::MAX bytes when non-empty (checked above);
        // readable for that length by the caller's contract.
        let v = unsafe { slice(vertices, floats) };
        s.update_vertices_strided(geom_id, v, vertex_count, stride)
    })
}

/// `&[]` for an empty array (whose pointer may be NULL), else the slice.
///
/// # Safety
/// If `len > 0`: `p` is non-null, aligned, and readable for `len` elements, not written meanwhile.
unsafe fn slice<'a, T>(p: *const T, len: usize) -> &'a [T] {
    if len == 0 {
        &[]
    } else {
        // SAFETY: the function's contract.
        unsafe { std::slice::from_raw_parts(p, len) }
    }
}

/// As [`slice`], writable.
///
/// # Safety
/// If `len > 0`: `p` is non-null, aligned, writable for `len` elements, not otherwise accessed
/// meanwhile.
unsafe fn slice_mut<'a, T>(p: *mut T, len: usize) -> &'a mut [T] {
    if len == 0 {
        &mut []
    } else {
        // SAFETY: the function's contract.
        unsafe { std::slice::from_raw_parts_mut(p, len) }
    }
}

/// Loads every shape of a Wavefront OBJ file (polygons triangulated) as one mesh, as
/// `kdr_scene_add_triangles` would add it. `path` is a NUL-terminated UTF-8 file name. A file
/// that cannot be opened or read is `KDR_ERROR_IO`. Malformed content is `KDR_ERROR_PARSE`,
/// with the line (and for bytes that are not UTF-8 text their byte offset) and what was
/// expected; so is a file without a triangle that can be hit (empty, vertices without faces,
/// only degenerate faces). The message names the path.
///
/// # Safety
/// `scene` is NULL or live; `path` is NULL or a NUL-terminated string; `out_geom_id` is NULL or
/// writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_add_obj(
    scene: *mut KdrScene,
    path: *const c_char,
    out_geom_id: *mut u32,
) -> KdrStatus {
    entry("kdr_scene_add_obj", || {
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        non_null(path, "path")?;
        non_null(out_geom_id, "out_geom_id")?;
        // SAFETY: non-null and NUL-terminated by the caller's contract.
        let path = unsafe { CStr::from_ptr(path) }
            .to_str()
            .map_err(|e| Error::invalid_argument(format!("path is not valid UTF-8 ({e})")))?;
        let id = s.add_obj(path)?;
        // SAFETY: non-null, writable by the caller's contract.
        unsafe { out_geom_id.write_unaligned(id) };
        Ok(())
    })
}

/// The safe API's options from the C struct, validating what only C can get wrong.
fn build_options(raw: &RawBuildOptions) -> Result<BuildOptions> {
    let intersector = Intersector::from_u32(raw.intersector).ok_or_else(|| {
        Error::invalid_argument(format!(
            "options->intersector {} is not a KdrIntersector value",
            raw.intersector
        ))
    })?;
    let axis_aligned_path = match raw.axis_aligned_path {
        0 => false,
        1 => true,
        x => {
            return Err(Error::invalid_argument(format!(
                "options->axis_aligned_path must be 0 or 1, got {x}"
            )));
        }
    };
    let quality = BuildQuality::from_u32(raw.quality).ok_or_else(|| {
        Error::invalid_argument(format!(
            "options->quality {} is not a KdrBuildQuality value",
            raw.quality
        ))
    })?;
    let structures = StructureSet::from_bits(raw.structures).ok_or_else(|| {
        Error::invalid_argument(format!(
            "options->structures {:#x} is not a non-empty set of KDR_STRUCTURE_* bits",
            raw.structures
        ))
    })?;
    let defaults = BuildOptions::default();
    let mut kd = defaults.kd;
    kd.traversal_cost = raw.traversal_cost;
    kd.intersection_cost = raw.intersection_cost;
    // 0 means "default" in both APIs for the depth; the safe API has no such value for the leaf.
    kd.max_depth = raw.max_depth;
    if raw.max_leaf_size != 0 {
        kd.max_leaf_size = raw.max_leaf_size;
    }
    let options = BuildOptions {
        intersector,
        axis_aligned_path,
        threads: raw.threads,
        kd,
        quality,
        structures,
    };
    options
        .validate()
        .map_err(|e| Error::new(e.kind(), format!("options->{}", e.message())))?;
    Ok(options)
}

/// The caller's options as this library's layout: its first `size` bytes (checked), which must
/// be zero past the fields this library knows.
///
/// # Safety
/// `options` is non-null and readable for 4 bytes, and for `size` bytes if that is a valid size.
unsafe fn read_options(options: *const KdrBuildOptions) -> Result<RawBuildOptions> {
    // SAFETY: 4 readable bytes by the caller's contract; `size` is first in every layout.
    let size = unsafe { options.cast::<u32>().read_unaligned() } as usize;
    let size = extensible_size(size, OPTIONS_SIZE_V3, "options->size")?;
    let bytes = options.cast::<u8>();
    let ours = std::mem::size_of::<RawBuildOptions>();
    for at in ours..size {
        // SAFETY: `size` readable bytes by the caller's contract.
        if unsafe { bytes.add(at).read() } != 0 {
            return Err(Error::invalid_argument(format!(
                "options->size {size}: byte {at} is set, past the {ours} bytes of the fields \
                 this library (contract v{}) knows; a newer header's option it cannot honour",
                super::KDR_CONTRACT_VERSION
            )));
        }
    }
    // SAFETY: `size >= ours` readable bytes; read as `RawBuildOptions` (same layout as
    // `KdrBuildOptions`, asserted in mod.rs) so that any enum bits are a valid value.
    Ok(unsafe { options.cast::<RawBuildOptions>().read_unaligned() })
}

/// Clears the "being built" flag however the build ends.
struct BuildingGuard<'a>(&'a AtomicBool);

impl Drop for BuildingGuard<'_> {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

/// Builds (or rebuilds, after more meshes were added) the acceleration structure. `options` may
/// be NULL for the defaults; every field is validated (`KDR_ERROR_INVALID_ARGUMENT` naming it).
/// A scene with no triangles builds fine and never hits. On failure the scene is as before (a
/// scene built before stays built). During the build, calls on this scene from the progress
/// callback return `KDR_ERROR_INVALID_STATE`.
///
/// # Safety
/// `scene` is NULL or live, used by no other call meanwhile; `options` is NULL or readable for
/// one `KdrBuildOptions`, whose `progress`, if not NULL, is a function of that type.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_build(
    scene: *mut KdrScene,
    options: *const KdrBuildOptions,
) -> KdrStatus {
    entry("kdr_scene_build", || {
        // SAFETY: the caller's contract on `scene`.
        let (building, s) = unsafe { scene_mut(scene) }?;
        let (opts, progress, user) = if options.is_null() {
            (BuildOptions::default(), None, std::ptr::null_mut())
        } else {
            // SAFETY: readable for its `size` by the caller's contract.
            let raw = unsafe { read_options(options) }?;
            (build_options(&raw)?, raw.progress, raw.progress_user)
        };
        building.store(true, Ordering::Release);
        let _clear = BuildingGuard(building);
        s.build_with_progress(&opts, &mut |f| {
            if let Some(cb) = progress {
                // SAFETY: a function of this type by the caller's contract, given its own
                // `progress_user`.
                unsafe { cb(user, f) }
            }
        })
    })
}

/// Figures of the built scene into the `size` bytes at `out_info`, its `size` set to the bytes
/// filled in and bytes past the fields this library knows zeroed. Called as
/// `kdr_scene_get_info(scene, out_info)`, the header's inline form, which passes
/// `sizeof(KdrSceneInfo)`. A `size` below 136 (the v3 layout), above 1024 or not a multiple of 8
/// is `KDR_ERROR_INVALID_ARGUMENT`; an unbuilt scene is `KDR_ERROR_INVALID_STATE`.
///
/// # Safety
/// `scene` is NULL or live; `out_info` is NULL or writable for `size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_get_info_sized(
    scene: *const KdrScene,
    out_info: *mut KdrSceneInfo,
    size: usize,
) -> KdrStatus {
    entry("kdr_scene_get_info_sized", || {
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        non_null(out_info, "out_info")?;
        let size = extensible_size(size, INFO_SIZE_V3, "size")?;
        let info = KdrSceneInfo::from(s.info()?);
        // SAFETY: non-null, `size` bytes writable by the caller's contract.
        unsafe { write_extensible(out_info, size, &info) };
        Ok(())
    })
}

/// What the header's `kdr_scene_get_info` is, for Rust callers of this module.
///
/// # Safety
/// As [`kdr_scene_get_info_sized`] with `size_of::<KdrSceneInfo>()`.
pub unsafe fn kdr_scene_get_info(scene: *const KdrScene, out_info: *mut KdrSceneInfo) -> KdrStatus {
    // SAFETY: the caller's contract.
    unsafe { kdr_scene_get_info_sized(scene, out_info, std::mem::size_of::<KdrSceneInfo>()) }
}

/// Adds an instance of the built scene `child` under the affine transform `xfm` (an addition of
/// contract v2): 12 floats, a 3x4 matrix row by row, from `child`'s space to `scene`'s
/// (`x' = xfm[0] x + xfm[1] y + xfm[2] z + xfm[3]`, then `y'` from `xfm[4..8]`, `z'` from
/// `xfm[8..12]`). On success `*out_geom_id` gets the instance's id, from the same counter as the
/// meshes' ids, and `scene` becomes unbuilt; `kdr_scene_build` takes `child`'s build as it is
/// then. Hits in the instance report it as `inst_id`, with `child`'s `geom_id` and `prim_id`;
/// `t`, `u`, `v` are those of the world ray, `ng` is transformed to world space. Instances are
/// one level deep: a `child` that has instances, or `child == scene`, is
/// `KDR_ERROR_INVALID_ARGUMENT`, and so is an `xfm` with a value that is not finite or without
/// an inverse; an unbuilt `child` is `KDR_ERROR_INVALID_STATE`. Rules: `child` must be built
/// before `scene` is, and must outlive it; rebuilding or changing `child` (or destroying it,
/// which the memory stays valid for) makes `scene`'s trace calls and builds return
/// `KDR_ERROR_INVALID_STATE` until `scene` is built again with `child` built (setting a mask or a
/// filter on `child` is such a change). `child`'s masks and filters apply in the instance
/// (contract v4): a ray's mask is tested against `scene`'s mask for the instance's id, which
/// hides all of it, and against the mask of each of `child`'s meshes; `child`'s filters see the
/// candidates in the instance with its id as `inst_id`, the ray in `child`'s space.
///
/// # Safety
/// `scene` is NULL or live, used by no other call meanwhile; `child` is NULL or live;
/// `xfm` is NULL or readable for 12 floats; `out_geom_id` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_add_instance(
    scene: *mut KdrScene,
    child: *const KdrScene,
    xfm: *const f32,
    out_geom_id: *mut u32,
) -> KdrStatus {
    entry("kdr_scene_add_instance", || {
        non_null(child, "child")?;
        non_null(xfm, "xfm")?;
        non_null(out_geom_id, "out_geom_id")?;
        if std::ptr::eq(scene.cast_const(), child) {
            return Err(Error::invalid_argument(
                "child is the scene itself (a scene cannot instance itself)",
            ));
        }
        // SAFETY: the caller's contract on `child` (a different scene from `scene`).
        let c = unsafe { scene_ref(child) }.map_err(|e| e.context("child"))?;
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        // SAFETY: non-null, readable for 12 floats by the caller's contract.
        let m: [f32; 12] = unsafe { xfm.cast::<[f32; 12]>().read_unaligned() };
        let id = s.add_instance(c, &m)?;
        // SAFETY: non-null, writable by the caller's contract.
        unsafe { out_geom_id.write_unaligned(id) };
        Ok(())
    })
}

/// Sets the visibility mask of mesh `geom_id` (an addition to the contract; every bit by
/// default): the rays of a `*_args` call whose `args->mask` shares no bit with it go through
/// the mesh as if it were not there, in every path. The calls without `args` trace with every
/// bit, so they see a mesh unless its mask is 0. A built scene stays built; the mask applies
/// from the next trace call, which must not run at the same time (it changes the scene). An
/// unknown `geom_id` is `KDR_ERROR_INVALID_ARGUMENT`.
///
/// # Safety
/// `scene` is NULL or live, used by no other call meanwhile.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_set_mesh_mask(
    scene: *mut KdrScene,
    geom_id: u32,
    mask: u32,
) -> KdrStatus {
    entry("kdr_scene_set_mesh_mask", || {
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        s.set_mesh_mask(geom_id, mask)
    })
}

/// An intersection filter (an addition to the contract): called with its `user` pointer for
/// each hit a trace call finds on its mesh before the ray takes it; nonzero takes the hit (in
/// an occlusion call: the ray is blocked), 0 rejects it (the traversal goes on as if the
/// triangle were not there). It runs on the tracing thread, from any number of threads at once
/// when they trace, may be called more than once for one triangle and ray, and must return
/// normally (no longjmp, no C++ exception). It may trace the scene; a call that would change a
/// scene (add, update, build, set a mask or filter, destroy) from inside it is refused with
/// `KDR_ERROR_INVALID_STATE`.
pub type KdrFilterFn =
    Option<unsafe extern "C" fn(user: *mut c_void, candidate: *const Candidate) -> i32>;

/// Sets the intersection filter of mesh `geom_id` to `filter`, called with `user` (an addition
/// to the contract). `filter` and `user` both NULL remove it; `filter` NULL with a `user` is
/// `KDR_ERROR_NULL_POINTER` (a filter to set, missing). A built scene stays built; the filter
/// applies from the next trace call. Every path calls it: `kdr_intersect1`/`kdr_occluded1`
/// (`candidate->ray_index` 0), the packets (the lane), the streams (the index). A filter that
/// rejects every hit and records it sees every triangle the ray crosses (all hits along a ray;
/// one triangle possibly more than once). An unknown `geom_id` is
/// `KDR_ERROR_INVALID_ARGUMENT`.
///
/// # Safety
/// `scene` is NULL or live, used by no other call meanwhile; `filter` is NULL or a function of
/// its type, callable with `user` from any thread that traces the scene, until it is replaced
/// or the scene destroyed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_scene_set_mesh_filter(
    scene: *mut KdrScene,
    geom_id: u32,
    filter: KdrFilterFn,
    user: *mut c_void,
) -> KdrStatus {
    entry("kdr_scene_set_mesh_filter", || {
        // SAFETY: the caller's contract on `scene`.
        let (_, s) = unsafe { scene_mut(scene) }?;
        let f = match filter {
            None if user.is_null() => None,
            None => {
                return Err(Error::new(
                    ErrorKind::NullPointer,
                    "filter is NULL but user is not (pass both NULL to remove a filter)",
                ));
            }
            Some(f) => Some(c_filter(f, user)),
        };
        s.set_mesh_filter(geom_id, f)
    })
}

/// A C filter and its user pointer, as the safe API's `Filter`: each call marked as inside a
/// filter for the thread (see `guard::FilterCall`).
fn c_filter(
    f: unsafe extern "C" fn(*mut c_void, *const Candidate) -> i32,
    user: *mut c_void,
) -> crate::Filter {
    struct User(*mut c_void);
    // SAFETY: the caller of `kdr_scene_set_mesh_filter` promises that the filter may be called
    // with `user` from any thread that traces the scene; kdray only passes the pointer on.
    unsafe impl Send for User {}
    // SAFETY: as for Send: kdray never dereferences it.
    unsafe impl Sync for User {}
    impl User {
        // A method, so that the closure captures the whole `User` (a field would be captured
        // as the bare pointer).
        fn ptr(&self) -> *mut c_void {
            self.0
        }
    }
    let user = User(user);
    std::sync::Arc::new(move |c: &Candidate| {
        let _inside = FilterCall::enter();
        // SAFETY: a function of this type by the caller's contract, given its own `user`; the
        // candidate lives through the call.
        unsafe { f(user.ptr(), c) != 0 }
    })
}

/// Closest hit of `*ray` in the closed interval [tnear, tfar] into `*hit`. On a miss
/// `hit->geom_id = KDR_INVALID_ID` and the rest is unspecified. A ray with a NaN or infinite
/// origin or direction, a zero direction, or tnear > tfar misses. `flags`: `KDR_TRACE_*` bits;
/// others are `KDR_ERROR_INVALID_ARGUMENT`. An unbuilt scene is `KDR_ERROR_INVALID_STATE`.
/// Any number of threads may trace a built scene at once.
///
/// # Safety
/// `scene` is NULL or live; `ray` is NULL or readable for one `KdrRay`; `hit` is NULL or
/// writable for one `KdrHit`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect1(
    scene: *const KdrScene,
    ray: *const Ray,
    hit: *mut Hit,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe { intersect1("kdr_intersect1", scene, ray, hit, || flags.into()) }
}

/// `kdr_intersect1` with trace arguments (an addition to the contract): `args->flags` as
/// `flags` there, and `args->mask` the ray's visibility mask (meshes whose mask, from
/// `kdr_scene_set_mesh_mask`, shares no bit with it are not there for the ray). `args` NULL is
/// `{KDR_TRACE_DEFAULT, 0xFFFFFFFF}`, the same as `kdr_intersect1`.
///
/// # Safety
/// As `kdr_intersect1`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect1_args(
    scene: *const KdrScene,
    ray: *const Ray,
    hit: *mut Hit,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe { intersect1("kdr_intersect1_args", scene, ray, hit, || trace_args(args)) }
}

/// The body of `kdr_intersect1` and `kdr_intersect1_args`.
///
/// # Safety
/// As `kdr_intersect1`.
#[inline(always)]
unsafe fn intersect1(
    name: &str,
    scene: *const KdrScene,
    ray: *const Ray,
    hit: *mut Hit,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        non_null(ray, "ray")?;
        non_null(hit, "hit")?;
        // SAFETY: non-null, readable by the caller's contract.
        let mut copy = MaybeUninit::uninit();
        let r = unsafe { ray_in(ray, &mut copy) };
        // SAFETY: non-null, writable by the caller's contract.
        s.intersect1_inline(r, args, |h| unsafe { hit.write_unaligned(h) })
    })
}

/// Whether anything lies on `*ray` within [tnear, tfar]: `*occluded` = 1 or 0. Rays and errors
/// as for `kdr_intersect1`.
///
/// # Safety
/// `scene` is NULL or live; `ray` is NULL or readable; `occluded` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded1(
    scene: *const KdrScene,
    ray: *const Ray,
    occluded: *mut i32,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe { occluded1("kdr_occluded1", scene, ray, occluded, || flags.into()) }
}

/// `kdr_occluded1` with trace arguments, as `kdr_intersect1_args`.
///
/// # Safety
/// As `kdr_occluded1`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded1_args(
    scene: *const KdrScene,
    ray: *const Ray,
    occluded: *mut i32,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        occluded1("kdr_occluded1_args", scene, ray, occluded, || {
            trace_args(args)
        })
    }
}

/// The body of `kdr_occluded1` and `kdr_occluded1_args`.
///
/// # Safety
/// As `kdr_occluded1`.
#[inline(always)]
unsafe fn occluded1(
    name: &str,
    scene: *const KdrScene,
    ray: *const Ray,
    occluded: *mut i32,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        non_null(ray, "ray")?;
        non_null(occluded, "occluded")?;
        // SAFETY: non-null, readable by the caller's contract.
        let mut copy = MaybeUninit::uninit();
        let r = unsafe { ray_in(ray, &mut copy) };
        let o = s.occluded1_inline(r, args)?;
        // SAFETY: non-null, writable by the caller's contract.
        unsafe { occluded.write_unaligned(o as i32) };
        Ok(())
    })
}

/// The trace arguments behind `args`: the defaults for NULL.
///
/// # Safety
/// `args` is NULL or readable for one `KdrTraceArgs`.
#[inline(always)]
unsafe fn trace_args(args: *const TraceArgs) -> TraceArgs {
    if args.is_null() {
        TraceArgs::default()
    } else {
        // SAFETY: readable by the caller's contract; C does not promise Rust's alignment.
        unsafe { args.read_unaligned() }
    }
}

/// The caller's ray where it is, when aligned: the traversal reads it a field at a time
/// (`Ray::load`), which a block copy here would undo. A misaligned one is copied into `copy`.
///
/// # Safety
/// `ray` is non-null and readable for one `Ray`.
unsafe fn ray_in(ray: *const Ray, copy: &mut MaybeUninit<Ray>) -> &Ray {
    if ray.is_aligned() {
        // SAFETY: aligned, readable by the caller's contract; every bit pattern is a Ray, and
        // the caller does not write it during the call.
        unsafe { &*ray }
    } else {
        // SAFETY: readable by the caller's contract; every bit pattern is a Ray.
        copy.write(unsafe { ray.read_unaligned() })
    }
}

/// A ray packet is 8 rows of 16 four-byte lanes, a hit packet 9, without padding; lane-wise
/// copies treat them as such.
const RAY_ROWS: usize = 8;
const HIT_ROWS: usize = 9;
const _: () = assert!(std::mem::size_of::<RayPacket16>() == RAY_ROWS * 16 * 4);
const _: () = assert!(std::mem::size_of::<HitPacket16>() == HIT_ROWS * 16 * 4);

fn lane_mask(valid: *const i32) -> [bool; 16] {
    // SAFETY: the callers checked `valid` non-null; it is readable for 16 int32 by their
    // contract.
    let v: [i32; 16] = unsafe { valid.cast::<[i32; 16]>().read_unaligned() };
    v.map(|x| x != 0)
}

/// The active lanes of a packet that is not 64-byte aligned, copied into one that is. Inactive
/// lanes are not read.
///
/// # Safety
/// `src` is readable for one packet.
unsafe fn gather_rays(src: *const RayPacket16, valid: &[bool; 16]) -> RayPacket16 {
    let mut dst = RayPacket16::default();
    let d = (&raw mut dst).cast::<u32>();
    let s = src.cast::<u32>();
    for row in 0..RAY_ROWS {
        for lane in (0..16).filter(|&l| valid[l]) {
            // SAFETY: within both packets (RAY_ROWS x 16 lanes of 4 bytes, asserted above); `d` is
            // aligned, `s` read unaligned. f32 and u32 take any bit pattern.
            unsafe {
                d.add(row * 16 + lane)
                    .write(s.add(row * 16 + lane).read_unaligned())
            };
        }
    }
    dst
}

/// The active lanes of `src` written into a packet that is not 64-byte aligned. Inactive lanes
/// are not written.
///
/// # Safety
/// `dst` is writable for one packet.
unsafe fn scatter_hits(src: &HitPacket16, dst: *mut HitPacket16, valid: &[bool; 16]) {
    let s = (src as *const HitPacket16).cast::<u32>();
    let d = dst.cast::<u32>();
    for row in 0..HIT_ROWS {
        for lane in (0..16).filter(|&l| valid[l]) {
            // SAFETY: within both packets, as in `gather_rays`.
            unsafe {
                d.add(row * 16 + lane)
                    .write_unaligned(s.add(row * 16 + lane).read())
            };
        }
    }
}

/// Closest hits of 16 rays (SoA). `valid[i] != 0` marks active lanes; inactive lanes of `rays`
/// and `hits` are neither read nor written. Per lane as `kdr_intersect1`. Packets should be
/// 64-byte aligned (the header declares the types so): then they are used in place; any other
/// (4-byte) alignment is accepted and costs a copy of the active lanes. `rays` and `hits` must
/// not overlap (`KDR_ERROR_INVALID_ARGUMENT`).
///
/// # Safety
/// `scene` is NULL or live; `valid` is NULL or readable for 16 int32; `rays` is NULL or readable
/// for one packet; `hits` is NULL or writable for one packet.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect16(
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    hits: *mut HitPacket16,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe { intersect16("kdr_intersect16", scene, valid, rays, hits, || flags.into()) }
}

/// `kdr_intersect16` with trace arguments, as `kdr_intersect1_args` (one mask for the packet).
///
/// # Safety
/// As `kdr_intersect16`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect16_args(
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    hits: *mut HitPacket16,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        intersect16("kdr_intersect16_args", scene, valid, rays, hits, || {
            trace_args(args)
        })
    }
}

/// The body of `kdr_intersect16` and `kdr_intersect16_args`.
///
/// # Safety
/// As `kdr_intersect16`.
unsafe fn intersect16(
    name: &str,
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    hits: *mut HitPacket16,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        non_null(valid, "valid")?;
        non_null(rays, "rays")?;
        non_null(hits, "hits")?;
        let size = std::mem::size_of::<RayPacket16>();
        if overlap(rays, size, hits, size) {
            return Err(Error::invalid_argument("rays and hits overlap"));
        }
        let mask = lane_mask(valid);
        let copy;
        let r: &RayPacket16 = if rays.is_aligned() {
            // SAFETY: aligned, readable by the caller's contract, not written meanwhile (it
            // does not overlap `hits`).
            unsafe { &*rays }
        } else {
            // SAFETY: readable by the caller's contract.
            copy = unsafe { gather_rays(rays, &mask) };
            &copy
        };
        if hits.is_aligned() {
            // SAFETY: aligned, writable by the caller's contract, disjoint from `r`.
            s.intersect16_inline(&mask, r, unsafe { &mut *hits }, args)
        } else {
            let mut h = HitPacket16::default();
            s.intersect16_inline(&mask, r, &mut h, args)?;
            // SAFETY: writable by the caller's contract.
            unsafe { scatter_hits(&h, hits, &mask) };
            Ok(())
        }
    })
}

/// Occlusion of 16 rays: `occluded[i]` = 1 or 0 for active lanes; inactive lanes of `rays` and
/// `occluded` are neither read nor written. Alignment as for `kdr_intersect16`.
///
/// # Safety
/// `scene` is NULL or live; `valid` is NULL or readable for 16 int32; `rays` is NULL or readable
/// for one packet; `occluded` is NULL or writable for 16 int32.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded16(
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    occluded: *mut i32,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        occluded16("kdr_occluded16", scene, valid, rays, occluded, || {
            flags.into()
        })
    }
}

/// `kdr_occluded16` with trace arguments, as `kdr_intersect1_args` (one mask for the packet).
///
/// # Safety
/// As `kdr_occluded16`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded16_args(
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    occluded: *mut i32,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        occluded16("kdr_occluded16_args", scene, valid, rays, occluded, || {
            trace_args(args)
        })
    }
}

/// The body of `kdr_occluded16` and `kdr_occluded16_args`.
///
/// # Safety
/// As `kdr_occluded16`.
unsafe fn occluded16(
    name: &str,
    scene: *const KdrScene,
    valid: *const i32,
    rays: *const RayPacket16,
    occluded: *mut i32,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        non_null(valid, "valid")?;
        non_null(rays, "rays")?;
        non_null(occluded, "occluded")?;
        let mask = lane_mask(valid);
        let mut out = [false; 16];
        if rays.is_aligned() {
            // SAFETY: aligned, readable by the caller's contract; `occluded` is written only
            // after this borrow ends.
            s.occluded16_inline(&mask, unsafe { &*rays }, &mut out, args)?;
        } else {
            // SAFETY: readable by the caller's contract.
            let r = unsafe { gather_rays(rays, &mask) };
            s.occluded16_inline(&mask, &r, &mut out, args)?;
        }
        for i in (0..16).filter(|&i| mask[i]) {
            // SAFETY: lane `i` of 16 writable int32, by the caller's contract.
            unsafe { occluded.add(i).write_unaligned(out[i] as i32) };
        }
        Ok(())
    })
}

/// Closest hits of `count` rays into `hits[0..count]`, each as `kdr_intersect1`. Neighbours in
/// the array are assumed coherent (e.g. one 4x4 tile after another), but any order gives the
/// same hits. `rays` and `hits` may be NULL only if `count` is 0, must be 4-byte aligned, and
/// must not overlap (`KDR_ERROR_INVALID_ARGUMENT`).
///
/// # Safety
/// `scene` is NULL or live; `rays` readable and `hits` writable for `count` elements (or NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect_stream(
    scene: *const KdrScene,
    rays: *const Ray,
    hits: *mut Hit,
    count: usize,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        intersect_stream("kdr_intersect_stream", scene, rays, hits, count, || {
            flags.into()
        })
    }
}

/// `kdr_intersect_stream` with trace arguments, as `kdr_intersect1_args` (one mask for the
/// stream).
///
/// # Safety
/// As `kdr_intersect_stream`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_intersect_stream_args(
    scene: *const KdrScene,
    rays: *const Ray,
    hits: *mut Hit,
    count: usize,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        let args = || trace_args(args);
        intersect_stream("kdr_intersect_stream_args", scene, rays, hits, count, args)
    }
}

/// The body of `kdr_intersect_stream` and `kdr_intersect_stream_args`.
///
/// # Safety
/// As `kdr_intersect_stream`.
unsafe fn intersect_stream(
    name: &str,
    scene: *const KdrScene,
    rays: *const Ray,
    hits: *mut Hit,
    count: usize,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        array(rays, count, "rays")?;
        array(hits.cast_const(), count, "hits")?;
        let bytes = count * std::mem::size_of::<Ray>();
        if overlap(rays, bytes, hits, bytes) {
            return Err(Error::invalid_argument("rays and hits overlap"));
        }
        // SAFETY: checked non-null, aligned, within isize::MAX and disjoint; readable /
        // writable for `count` by the caller's contract.
        let (r, h) = unsafe { (slice(rays, count), slice_mut(hits, count)) };
        s.intersect_stream_inline(r, h, args)
    })
}

/// Occlusion of `count` rays into `occluded[0..count]` (1 or 0), each as `kdr_occluded1`.
/// Arrays as for `kdr_intersect_stream`.
///
/// # Safety
/// `scene` is NULL or live; `rays` readable and `occluded` writable for `count` elements (or
/// NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded_stream(
    scene: *const KdrScene,
    rays: *const Ray,
    occluded: *mut i32,
    count: usize,
    flags: u32,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        occluded_stream("kdr_occluded_stream", scene, rays, occluded, count, || {
            flags.into()
        })
    }
}

/// `kdr_occluded_stream` with trace arguments, as `kdr_intersect1_args` (one mask for the
/// stream).
///
/// # Safety
/// As `kdr_occluded_stream`; `args` is NULL or readable for one `KdrTraceArgs`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_occluded_stream_args(
    scene: *const KdrScene,
    rays: *const Ray,
    occluded: *mut i32,
    count: usize,
    args: *const TraceArgs,
) -> KdrStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        let args = || trace_args(args);
        occluded_stream(
            "kdr_occluded_stream_args",
            scene,
            rays,
            occluded,
            count,
            args,
        )
    }
}

/// The body of `kdr_occluded_stream` and `kdr_occluded_stream_args`.
///
/// # Safety
/// As `kdr_occluded_stream`.
unsafe fn occluded_stream(
    name: &str,
    scene: *const KdrScene,
    rays: *const Ray,
    occluded: *mut i32,
    count: usize,
    args: impl FnOnce() -> TraceArgs,
) -> KdrStatus {
    entry(name, || {
        let args = args();
        // SAFETY: the caller's contract on `scene`.
        let s = unsafe { scene_ref(scene) }?;
        array(rays, count, "rays")?;
        array(occluded.cast_const(), count, "occluded")?;
        if overlap(
            rays,
            count * std::mem::size_of::<Ray>(),
            occluded,
            count * 4,
        ) {
            return Err(Error::invalid_argument("rays and occluded overlap"));
        }
        // SAFETY: as in `kdr_intersect_stream`.
        let (r, o) = unsafe { (slice(rays, count), slice_mut(occluded, count)) };
        // The safe API answers in bools: go through a small buffer, in chunks that keep whole
        // packets together. State and flags are checked once, before anything is written, so
        // a failure leaves `occluded` untouched.
        s.occluded_stream(&[], &mut [], args)?;
        const CHUNK: usize = 1024;
        let mut buf = [false; CHUNK];
        for (k, (rc, oc)) in r.chunks(CHUNK).zip(o.chunks_mut(CHUNK)).enumerate() {
            let b = &mut buf[..rc.len()];
            // Numbered from the chunk's first ray, for the filters.
            s.occluded_stream_from(rc, b, args, k * CHUNK)?;
            for (dst, &src) in oc.iter_mut().zip(b.iter()) {
                *dst = src as i32;
            }
        }
        Ok(())
    })
}

/// The origin for a secondary (shadow, bounce, ambient-occlusion) ray leaving the surface at hit
/// point `p` on the side `ng` points to, into `out`: `p` moved along the geometric normal by
/// 255 to 257 ulps of its largest coordinate (a fixed 2^-16 where every coordinate is below
/// 1/32), after Wächter and Binder (Ray Tracing Gems, 2019, ch. 6). Far enough that the new ray
/// does not hit the surface it starts on at any distance from the origin, near enough that it
/// does not skip geometry a few hundred ulps away; start it at `tnear = 0`. `ng` need not be
/// normalised: pass `hit.ng`, flipped to face the side the ray leaves. A NaN or infinite
/// coordinate in `p` or `ng`, or a zero `ng`, is `KDR_ERROR_INVALID_ARGUMENT` naming it. `out`
/// may be `p` itself.
///
/// # Safety
/// `p` and `ng` are NULL or readable for 3 floats; `out` is NULL or writable for 3 floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn kdr_offset_ray_origin(
    p: *const f32,
    ng: *const f32,
    out: *mut f32,
) -> KdrStatus {
    entry("kdr_offset_ray_origin", || {
        non_null(p, "p")?;
        non_null(ng, "ng")?;
        non_null(out, "out")?;
        // SAFETY: non-null and readable for 3 floats by the caller's contract; C does not
        // promise Rust's array alignment, hence unaligned. Read before `out` is written, so
        // `out` may alias them.
        let (pv, nv) = unsafe {
            (
                p.cast::<[f32; 3]>().read_unaligned(),
                ng.cast::<[f32; 3]>().read_unaligned(),
            )
        };
        for (name, v) in [("p", pv), ("ng", nv)] {
            if let Some(i) = v.iter().position(|c| !c.is_finite()) {
                return Err(Error::invalid_argument(format!(
                    "{name}[{i}] is {} (must be finite)",
                    v[i]
                )));
            }
        }
        if nv == [0.0; 3] {
            return Err(Error::invalid_argument("ng is the zero vector"));
        }
        let o = crate::offset::offset_ray_origin(pv, nv);
        // SAFETY: non-null, writable for 3 floats by the caller's contract.
        unsafe { out.cast::<[f32; 3]>().write_unaligned(o) };
        Ok(())
    })
}

/// The stride in floats and the floats read of `vertex_count` vertices `vertex_stride` bytes
/// apart (the last one's xyz only), as `kdr_scene_add_triangles` and `kdr_scene_update_vertices`
/// take them.
fn strided_vertices(vertex_count: usize, vertex_stride: usize) -> Result<(usize, usize)> {
    if vertex_stride < 12 {
        return Err(Error::invalid_argument(format!(
            "vertex_stride {vertex_stride} is below 12 bytes (one xyz of floats)"
        )));
    }
    if !vertex_stride.is_multiple_of(4) {
        return Err(Error::invalid_argument(format!(
            "vertex_stride {vertex_stride} is not a multiple of 4 bytes"
        )));
    }
    let stride = vertex_stride / 4;
    let floats = match vertex_count {
        0 => 0,
        n => (n - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(3))
            .ok_or_else(|| {
                Error::invalid_argument(format!(
                    "vertex_count {vertex_count} at vertex_stride {vertex_stride} overflows"
                ))
            })?,
    };
    Ok((stride, floats))
}
