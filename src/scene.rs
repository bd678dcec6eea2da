//! The safe Rust API: a scene of meshes, built once into TriAccel records and a kd-tree, then
//! traced from any number of threads. The C ABI (`ffi`) is a thin shell over this.

use crate::error::{Error, ErrorKind, Result, try_vec};
use crate::geometry::{Mesh, TriAccel, obj};
use crate::kdtree::{self, KdBuildParams, KdTree, Progress};
use crate::kernels::triaccel::NO_HIT;
use crate::ray::{Hit, HitPacket16, INVALID_ID, Ray, RayPacket16, flags};
use crate::traverse::{packet, single, stream};
use glam::Vec3;
use std::path::Path;
use std::time::Instant;

/// The ray/triangle test a scene is built for.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Intersector {
    /// The paper's TriAccel test (Plücker/barycentric hybrid). Default.
    #[default]
    TriaccelPluecker = 0,
    /// Woop, Benthin and Wald 2013: watertight.
    Watertight = 1,
    /// Möller and Trumbore 1997.
    MollerTrumbore = 2,
    /// Wald 2004's projection test.
    TriaccelProjection = 3,
}

impl Intersector {
    pub fn from_u32(x: u32) -> Option<Intersector> {
        Some(match x {
            0 => Intersector::TriaccelPluecker,
            1 => Intersector::Watertight,
            2 => Intersector::MollerTrumbore,
            3 => Intersector::TriaccelProjection,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Intersector::TriaccelPluecker => "TRIACCEL_PLUECKER",
            Intersector::Watertight => "WATERTIGHT",
            Intersector::MollerTrumbore => "MOLLER_TRUMBORE",
            Intersector::TriaccelProjection => "TRIACCEL_PROJECTION",
        }
    }
}

/// How to build a scene. `Default` gives the library's defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildOptions {
    pub intersector: Intersector,
    /// Special-case axis-aligned triangles in the kernel (default on).
    pub axis_aligned_path: bool,
    /// Build threads; 0 = all cores.
    pub threads: u32,
    /// kd-tree cost model and limits; 0 for `max_depth` means the default for the scene's size.
    pub kd: KdBuildParams,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            intersector: Intersector::TriaccelPluecker,
            axis_aligned_path: true,
            threads: 0,
            kd: KdBuildParams::default(),
        }
    }
}

/// Most build threads a scene accepts: a garbage count from C must not spawn billions.
pub const MAX_BUILD_THREADS: u32 = 1024;

impl BuildOptions {
    /// Checks every field; the message names the one at fault.
    pub fn validate(&self) -> Result<()> {
        if self.threads > MAX_BUILD_THREADS {
            return Err(Error::invalid_argument(format!(
                "threads {} exceeds the limit {MAX_BUILD_THREADS}",
                self.threads
            )));
        }
        let k = &self.kd;
        let positive = |name: &str, x: f32| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid_argument(format!(
                    "{name} must be finite and > 0, got {x}"
                )))
            }
        };
        positive("traversal_cost", k.traversal_cost)?;
        positive("intersection_cost", k.intersection_cost)?;
        if !(k.empty_bonus.is_finite() && (0.0..1.0).contains(&k.empty_bonus)) {
            return Err(Error::invalid_argument(format!(
                "empty_bonus must be in [0, 1), got {}",
                k.empty_bonus
            )));
        }
        if k.max_depth > kdtree::MAX_DEPTH_LIMIT {
            return Err(Error::invalid_argument(format!(
                "max_depth {} exceeds the limit {}",
                k.max_depth,
                kdtree::MAX_DEPTH_LIMIT
            )));
        }
        if k.max_leaf_size == 0 || k.max_leaf_size > kdtree::node::MAX_NODE_INDEX {
            return Err(Error::invalid_argument(format!(
                "max_leaf_size must be in 1..={}, got {}",
                kdtree::node::MAX_NODE_INDEX,
                k.max_leaf_size
            )));
        }
        if self.intersector != Intersector::TriaccelPluecker {
            return Err(Error::invalid_argument(format!(
                "intersector {} is not implemented in this version (only TRIACCEL_PLUECKER)",
                self.intersector.name()
            )));
        }
        Ok(())
    }
}

/// Figures of a built scene.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SceneInfo {
    pub triangles: u64,
    pub invalid_triangles: u64,
    pub axis_aligned_triangles: u64,
    pub nodes: u64,
    pub leaves: u64,
    pub references: u64,
    pub max_depth: u32,
    pub intersector: Intersector,
    pub bytes_triangles: u64,
    pub bytes_nodes: u64,
    pub bytes_references: u64,
    /// All memory the scene holds: the above plus its copies of the meshes.
    pub bytes_total: u64,
    pub build_seconds: f64,
    pub sah_cost: f32,
}

/// What a build produces; immutable, shared by all tracing threads.
#[derive(Debug)]
pub(crate) struct Accel {
    pub(crate) tris: Vec<TriAccel>,
    pub(crate) tree: KdTree,
    pub(crate) options: BuildOptions,
    pub(crate) info: SceneInfo,
}

/// A scene: meshes, and once built, the acceleration structure over them.
#[derive(Debug, Default)]
pub struct Scene {
    meshes: Vec<Mesh>,
    accel: Option<Accel>,
}

impl Scene {
    pub fn new() -> Scene {
        Scene::default()
    }

    /// Adds a mesh; returns its id (0, 1, 2, ... in call order). The scene becomes unbuilt.
    pub fn add_mesh(&mut self, mesh: Mesh) -> Result<u32> {
        if self.meshes.len() >= INVALID_ID as usize {
            return Err(Error::invalid_argument("too many meshes"));
        }
        self.meshes
            .try_reserve(1)
            .map_err(|_| Error::out_of_memory("the mesh list"))?;
        self.meshes.push(mesh);
        self.accel = None;
        Ok(self.meshes.len() as u32 - 1)
    }

    /// Loads every shape of an OBJ file as one mesh.
    pub fn add_obj(&mut self, path: impl AsRef<Path>) -> Result<u32> {
        let mesh = obj::load_obj(path)?;
        self.add_mesh(mesh)
    }

    pub fn meshes(&self) -> &[Mesh] {
        &self.meshes
    }

    pub fn is_built(&self) -> bool {
        self.accel.is_some()
    }

    /// Builds (or rebuilds) the acceleration structure. On error the scene is unchanged.
    pub fn build(&mut self, options: &BuildOptions) -> Result<()> {
        self.build_with_progress(options, &mut |_| {})
    }

    /// As [`Scene::build`], calling `progress` with a monotone fraction ending at 1, from the
    /// calling thread.
    pub fn build_with_progress(
        &mut self,
        options: &BuildOptions,
        progress: &mut dyn FnMut(f32),
    ) -> Result<()> {
        options.validate()?;
        // A KDRAY_ISA this CPU cannot run refuses here, before anything is traced with it.
        crate::kernels::dispatch::isa()?;
        let start = Instant::now();
        let cell = Progress::new();
        let meshes = &self.meshes;
        // The build runs on its own thread (and rayon's pool below it) so that the callback is
        // only ever called here, on the caller's thread, as the C contract promises.
        let caller = std::thread::current();
        let result = std::thread::scope(|s| {
            let worker = s.spawn(|| -> Result<Accel> {
                let _wake = WakeOnDrop(caller.clone());
                if options.threads == 0 {
                    build_accel(meshes, options, &cell)
                } else {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(options.threads as usize)
                        .build()
                        .map_err(|e| {
                            Error::new(ErrorKind::Internal, format!("thread pool: {e}"))
                        })?;
                    pool.install(|| build_accel(meshes, options, &cell))
                }
            });
            let mut reported = 0.0f32;
            while !worker.is_finished() {
                let f = cell.get().min(0.999);
                if f > reported {
                    reported = f;
                    progress(f);
                }
                std::thread::park_timeout(std::time::Duration::from_millis(5));
            }
            worker.join()
        });
        let mut accel = match result {
            Ok(r) => r?,
            Err(panic) => std::panic::resume_unwind(panic),
        };
        progress(1.0);
        accel.info.build_seconds = start.elapsed().as_secs_f64();
        self.accel = Some(accel);
        Ok(())
    }

    /// Figures of the built scene.
    pub fn info(&self) -> Result<SceneInfo> {
        Ok(self.accel()?.info)
    }

    pub(crate) fn accel(&self) -> Result<&Accel> {
        self.accel.as_ref().ok_or_else(|| {
            Error::new(
                ErrorKind::InvalidState,
                "the scene is not built (call build first)",
            )
        })
    }

    /// Closest hit in `[tnear, tfar]`; [`Hit::MISS`] (geom_id = INVALID_ID) on a miss.
    pub fn intersect1(&self, ray: &Ray, trace_flags: u32) -> Result<Hit> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        Ok(a.intersect1(ray))
    }

    /// Whether anything lies on the ray within `[tnear, tfar]`.
    pub fn occluded1(&self, ray: &Ray, trace_flags: u32) -> Result<bool> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        Ok(a.occluded1(ray))
    }

    /// 16 rays; lanes with `valid[i] == false` are neither read nor written.
    pub fn intersect16(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        hits: &mut HitPacket16,
        trace_flags: u32,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        let lanes = lane_bits(valid);
        let h = packet::intersect16(&a.tree, &a.tris, rays, lanes, a.opts(trace_flags));
        for i in (0..16).filter(|&i| valid[i]) {
            hits.set(i, &a.hit_or_miss(h.t[i], h.u[i], h.v[i], h.id[i]));
        }
        Ok(())
    }

    /// 16 occlusion rays; lanes with `valid[i] == false` are neither read nor written.
    pub fn occluded16(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        occluded: &mut [bool; 16],
        trace_flags: u32,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        let lanes = lane_bits(valid);
        let blocked = packet::occluded16(&a.tree, &a.tris, rays, lanes, a.opts(trace_flags));
        for i in (0..16).filter(|&i| valid[i]) {
            occluded[i] = blocked & (1 << i) != 0;
        }
        Ok(())
    }

    /// Any number of rays, in any order (neighbours are assumed coherent).
    pub fn intersect_stream(&self, rays: &[Ray], hits: &mut [Hit], trace_flags: u32) -> Result<()> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        check_lengths(rays.len(), hits.len())?;
        stream::intersect(&a.tree, &a.tris, rays, a.opts(trace_flags), &mut |i, h| {
            hits[i] = match h {
                Some((t, u, v, id)) => a.hit_record(t, u, v, id),
                None => Hit::MISS,
            }
        });
        Ok(())
    }

    /// Occlusion for any number of rays.
    pub fn occluded_stream(
        &self,
        rays: &[Ray],
        occluded: &mut [bool],
        trace_flags: u32,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(trace_flags)?;
        check_lengths(rays.len(), occluded.len())?;
        stream::occluded(&a.tree, &a.tris, rays, a.opts(trace_flags), &mut |i, o| {
            occluded[i] = o
        });
        Ok(())
    }
}

/// Wakes the reporting thread when the build ends, panic or not.
struct WakeOnDrop(std::thread::Thread);

impl Drop for WakeOnDrop {
    fn drop(&mut self) {
        self.0.unpark();
    }
}

fn check_flags(f: u32) -> Result<()> {
    if f & !flags::ALL != 0 {
        return Err(Error::invalid_argument(format!(
            "flags 0x{f:x} has unknown bits 0x{:x}",
            f & !flags::ALL
        )));
    }
    Ok(())
}

fn lane_bits(valid: &[bool; 16]) -> u32 {
    (0..16).filter(|&i| valid[i]).map(|i| 1u32 << i).sum()
}

fn check_lengths(rays: usize, out: usize) -> Result<()> {
    if rays != out {
        return Err(Error::invalid_argument(format!(
            "{rays} rays but room for {out} results"
        )));
    }
    Ok(())
}

impl Accel {
    #[inline]
    pub(crate) fn intersect1(&self, ray: &Ray) -> Hit {
        if !ray.is_valid() {
            return Hit::MISS;
        }
        match single::trace::<false>(&self.tree, &self.tris, ray, self.options.axis_aligned_path) {
            Some((t, u, v, id)) => self.hit_record(t, u, v, id),
            None => Hit::MISS,
        }
    }

    #[inline]
    pub(crate) fn occluded1(&self, ray: &Ray) -> bool {
        ray.is_valid()
            && single::trace::<true>(&self.tree, &self.tris, ray, self.options.axis_aligned_path)
                .is_some()
    }

    /// The traversal switches for a call with `trace_flags` (already checked).
    #[inline]
    pub(crate) fn opts(&self, trace_flags: u32) -> packet::Opts {
        packet::Opts {
            axis_aligned_path: self.options.axis_aligned_path,
            mailbox: trace_flags & flags::NO_MAILBOX == 0,
        }
    }

    /// [`Accel::hit_record`], or a miss for [`NO_HIT`].
    #[inline]
    pub(crate) fn hit_or_miss(&self, t: f32, u: f32, v: f32, id: u32) -> Hit {
        if id == NO_HIT {
            Hit::MISS
        } else {
            self.hit_record(t, u, v, id)
        }
    }

    /// The user-facing hit from the kernel's `(t, u, v, TriAccel index)`.
    #[inline]
    pub(crate) fn hit_record(&self, t: f32, u: f32, v: f32, id: u32) -> Hit {
        let tri = &self.tris[id as usize];
        Hit {
            t,
            u,
            v,
            ng: tri.normal(),
            prim_id: tri.prim_id,
            geom_id: tri.geom_id,
        }
    }
}

fn build_accel(meshes: &[Mesh], options: &BuildOptions, progress: &Progress) -> Result<Accel> {
    let total: usize = meshes.iter().map(|m| m.triangle_count()).sum();
    let mut tris = try_vec::<TriAccel>(total, "TriAccel records")?;
    let mut corners = try_vec::<[Vec3; 3]>(total, "triangle corners")?;
    let mut info = SceneInfo {
        triangles: total as u64,
        intersector: options.intersector,
        ..Default::default()
    };
    for (g, mesh) in meshes.iter().enumerate() {
        for i in 0..mesh.triangle_count() {
            let p = mesh.triangle(i);
            match TriAccel::new(p, i as u32, g as u32) {
                Some(rec) => {
                    info.axis_aligned_triangles += rec.is_axis_aligned() as u64;
                    tris.push(rec);
                    corners.push(p);
                }
                None => info.invalid_triangles += 1,
            }
        }
    }
    tris.shrink_to_fit();
    let tree = kdtree::build(&corners, &options.kd, progress)?;
    drop(corners);
    info.nodes = tree.nodes.len() as u64;
    info.leaves = tree.leaves;
    info.references = tree.references;
    info.max_depth = tree.max_depth;
    info.sah_cost = tree.sah_cost;
    info.bytes_triangles = (tris.capacity() * std::mem::size_of::<TriAccel>()) as u64;
    info.bytes_nodes = tree.bytes_nodes() as u64;
    info.bytes_references = tree.bytes_references() as u64;
    let mesh_bytes: usize =
        meshes.iter().map(|m| m.bytes()).sum::<usize>() + std::mem::size_of_val(meshes);
    info.bytes_total = info.bytes_triangles
        + info.bytes_nodes
        + info.bytes_references
        + mesh_bytes as u64
        + std::mem::size_of::<Accel>() as u64;
    Ok(Accel {
        tris,
        tree,
        options: *options,
        info,
    })
}
