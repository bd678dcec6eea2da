//! The safe Rust API: a scene of meshes, built once into per-triangle records for the chosen
//! intersector and a kd-tree, then traced from any number of threads. The C ABI (`ffi`) is a thin
//! shell over this.

use crate::accel::Structures;
use crate::build;
use crate::error::{Error, ErrorKind, Result, try_vec};
use crate::geometry::{Mesh, MeshBuffers, obj};
use crate::instance::{InstanceDef, Instances, LaneRays, Published, Snapshot, Transform};
use crate::kdtree::{self, KdBuildParams, Progress};
pub use crate::kernels::Intersector;
use crate::kernels::intersector::{Records, with_records};
use crate::kernels::{Blocks, Context, NO_HIT, Primitive};
use crate::ray::{Hit, HitPacket16, INVALID_ID, Ray, RayPacket16, TraceArgs, flags};
use crate::traverse::hooks::{Filter, Hooks, MeshHooks, NoHooks};
use crate::traverse::{self, packet, stream};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Which build a scene gets (`KdrBuildQuality` in C): the kd-tree's exact or binned build, or
/// after the vertices moved a refit of the build before. HIGH and FAST make the same kind of
/// tree (same nodes, every path and intersector traces it), bounded on any input by the
/// reference budget ([`KdBuildParams::reference_budget`]); the wide BVH, where the scene has one,
/// is built the same way by both.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum BuildQuality {
    /// The SAH build with perfect splits: the exact algorithm (Wald and Havran 2006: sorted
    /// events, every candidate plane, straddlers clipped to the child voxels) in every node of
    /// at most 1,024 triangles, the binned SAH of [`BuildQuality::Fast`] above them (parallel
    /// from the root; trees within 1% of the exact algorithm's SAH cost on the models measured):
    /// the best trees. Default.
    #[default]
    High = 0,
    /// A binned SAH build (Shevtsov et al. 2007; 8 to 32 bins per axis above 8 triangles, the
    /// exact sweep below, straddlers clipped against the new plane only), parallel from the
    /// root: for scenes rebuilt every frame.
    Fast = 1,
    /// After the vertices moved ([`Scene::update_vertices`], [`Scene::set_shared_buffers`]):
    /// the wide BVH of the build before refit, its boxes made again over the moved triangles
    /// and its shape kept (Embree's `RTC_BUILD_QUALITY_REFIT`), and the kd-tree, where the
    /// scene holds one, built again with [`BuildQuality::Fast`] (a kd-tree's planes cannot
    /// follow its triangles): faster than a FAST build, several times with the wide BVH alone.
    /// The refit tree traces slower the further the triangles moved from where its build saw
    /// them, so build afresh now and then. Where there is nothing to refit (no build before, meshes or instances added since,
    /// other intersector or structures, no wide BVH, a triangle that could be hit and no
    /// longer can or the other way round) the build is a [`BuildQuality::Fast`] one, which
    /// [`SceneInfo::quality`] then says. The hits are those of any build: every path finds the
    /// closest hit the kernel reports.
    Refit = 2,
}

impl BuildQuality {
    /// The quality with this `KdrBuildQuality` value, `None` for any other number.
    ///
    /// ```
    /// use kdray::BuildQuality;
    /// assert_eq!(BuildQuality::from_u32(1), Some(BuildQuality::Fast));
    /// assert_eq!(BuildQuality::from_u32(3), None);
    /// ```
    pub fn from_u32(x: u32) -> Option<BuildQuality> {
        match x {
            0 => Some(BuildQuality::High),
            1 => Some(BuildQuality::Fast),
            2 => Some(BuildQuality::Refit),
            _ => None,
        }
    }

    /// The build made where there is nothing to refit: [`BuildQuality::Fast`] for a refit.
    pub(crate) fn afresh(self) -> BuildQuality {
        match self {
            BuildQuality::Refit => BuildQuality::Fast,
            q => q,
        }
    }

    /// The name of the C enum value without its `KDR_BUILD_QUALITY_` prefix.
    pub fn name(self) -> &'static str {
        match self {
            BuildQuality::High => "HIGH",
            BuildQuality::Fast => "FAST",
            BuildQuality::Refit => "REFIT",
        }
    }

    /// The default quality of this process: [`BuildQuality::High`], unless the environment
    /// variable `KDRAY_BUILD_QUALITY` says `high`, `fast` or `refit` (read once; empty counts as
    /// unset; for running a whole test suite or program with the other build). Another value is an
    /// error, which [`Scene::build`] reports.
    pub fn from_env() -> Result<BuildQuality> {
        static CHOICE: std::sync::OnceLock<Result<BuildQuality>> = std::sync::OnceLock::new();
        CHOICE
            .get_or_init(|| {
                env_choice(
                    "KDRAY_BUILD_QUALITY",
                    &[
                        ("high", BuildQuality::High),
                        ("fast", BuildQuality::Fast),
                        ("refit", BuildQuality::Refit),
                    ],
                )
            })
            .clone()
    }
}

/// How to build a scene. `Default` gives the library's defaults; [`Scene::build`] checks every
/// field first (see [`BuildOptions::validate`]).
///
/// ```
/// use kdray::BuildOptions;
/// let mut o = BuildOptions::default();
/// o.threads = 2;
/// o.kd.max_leaf_size = 8;
/// assert!(o.validate().is_ok());
/// o.kd.traversal_cost = f32::NAN;
/// assert!(o.validate().unwrap_err().message().contains("traversal_cost"));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildOptions {
    /// The ray/triangle test (default [`Intersector::TriaccelPluecker`], the paper's).
    pub intersector: Intersector,
    /// Special-case axis-aligned triangles in the kernel (default on).
    pub axis_aligned_path: bool,
    /// Build threads; 0 = all cores (rayon's global pool); at most [`MAX_BUILD_THREADS`].
    pub threads: u32,
    /// kd-tree cost model and limits; 0 for `max_depth` means the default for the scene's size.
    pub kd: KdBuildParams,
    /// Which build (default [`BuildQuality::High`], or what `KDRAY_BUILD_QUALITY` says: see
    /// [`BuildQuality::from_env`]).
    pub quality: BuildQuality,
    /// Which acceleration structures the build makes (default [`StructureSet::BOTH`], or what
    /// `KDRAY_STRUCTURES` says: see [`StructureSet::from_env`]).
    pub structures: StructureSet,
}

/// Which acceleration structures a scene is built with (`KdrBuildOptions.structures` in C, a
/// set of `KDR_STRUCTURE_*` bits): at least one. Every path traces a scene with either alone and
/// reports the same hits; each structure serves the rays it suits best when the scene has both.
///
/// ```
/// use kdray::StructureSet;
/// assert_eq!(StructureSet::from_bits(3), Some(StructureSet::BOTH));
/// assert_eq!(StructureSet::from_bits(0), None);
/// assert_eq!(StructureSet::WIDE_BVH.bits(), 2);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct StructureSet {
    /// The SAH kd-tree ([`crate::kdtree`]): what 16-ray packets walk (the paper's traversal).
    pub kd_tree: bool,
    /// The wide BVH ([`crate::wide`]): what single rays walk, and the rays that packets and
    /// streams trace one by one: fewer, wider steps per ray for a path tracer's incoherent rays.
    pub wide_bvh: bool,
}

impl StructureSet {
    /// Both structures: packets walk the kd-tree, single rays the wide BVH. The default.
    pub const BOTH: StructureSet = StructureSet {
        kd_tree: true,
        wide_bvh: true,
    };
    /// The kd-tree alone: single rays walk it too.
    pub const KD_TREE: StructureSet = StructureSet {
        kd_tree: true,
        wide_bvh: false,
    };
    /// The wide BVH alone: packets are traced through it lane by lane.
    pub const WIDE_BVH: StructureSet = StructureSet {
        kd_tree: false,
        wide_bvh: true,
    };

    /// The C bits: `KDR_STRUCTURE_KD_TREE` (1) and `KDR_STRUCTURE_WIDE_BVH` (2).
    pub const fn bits(self) -> u32 {
        self.kd_tree as u32 | (self.wide_bvh as u32) << 1
    }

    /// The set of C bits `x`; `None` for an empty set or an unknown bit.
    pub fn from_bits(x: u32) -> Option<StructureSet> {
        let set = StructureSet {
            kd_tree: x & 1 != 0,
            wide_bvh: x & 2 != 0,
        };
        (x & !3 == 0 && x != 0).then_some(set)
    }

    /// The default of this process: [`StructureSet::BOTH`], unless the environment variable
    /// `KDRAY_STRUCTURES` says `both`, `kd` or `wide` (read once; empty counts as unset; for
    /// running a whole test suite or program with one structure). Another value is an error,
    /// which [`Scene::build`] reports.
    pub fn from_env() -> Result<StructureSet> {
        static CHOICE: std::sync::OnceLock<Result<StructureSet>> = std::sync::OnceLock::new();
        CHOICE
            .get_or_init(|| {
                env_choice(
                    "KDRAY_STRUCTURES",
                    &[
                        ("both", StructureSet::BOTH),
                        ("kd", StructureSet::KD_TREE),
                        ("wide", StructureSet::WIDE_BVH),
                    ],
                )
            })
            .clone()
    }
}

/// The value the environment variable `var` names among `choices` (case and surrounding space
/// ignored), the first choice when it is unset or empty, and an error naming the choices for
/// anything else.
fn env_choice<T: Copy>(var: &str, choices: &[(&str, T)]) -> Result<T> {
    let value = std::env::var(var).unwrap_or_default();
    let key = value.trim().to_ascii_lowercase();
    if key.is_empty() {
        return Ok(choices[0].1);
    }
    match choices.iter().find(|(name, _)| *name == key) {
        Some(&(_, choice)) => Ok(choice),
        None => {
            let names: Vec<&str> = choices.iter().map(|(name, _)| *name).collect();
            Err(Error::invalid_argument(format!(
                "{var}={value} is not one of {}",
                names.join(", ")
            )))
        }
    }
}

impl Default for StructureSet {
    fn default() -> Self {
        StructureSet::BOTH
    }
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            intersector: Intersector::TriaccelPluecker,
            axis_aligned_path: true,
            threads: 0,
            kd: KdBuildParams::default(),
            quality: BuildQuality::from_env().unwrap_or_default(),
            structures: StructureSet::from_env().unwrap_or_default(),
        }
    }
}

/// Most build threads a scene accepts: a garbage count from C must not spawn billions.
pub const MAX_BUILD_THREADS: u32 = 1024;

impl BuildOptions {
    /// Checks every field; the error ([`ErrorKind::InvalidArgument`]) names the one at fault.
    pub fn validate(&self) -> Result<()> {
        if !(self.structures.kd_tree || self.structures.wide_bvh) {
            return Err(Error::invalid_argument(
                "structures is empty: a scene needs the kd-tree, the wide BVH or both",
            ));
        }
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
        Ok(())
    }
}

/// Figures of a built scene ([`Scene::info`]; `KdrSceneInfo` in C).
///
/// ```
/// use kdray::{BuildOptions, Mesh, Scene};
/// let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 2.0, 2.0]];
/// // The second triangle has zero area: kept in the id space, never hit, counted.
/// let mesh = Mesh::new(&v, &[[0, 1, 2], [3, 3, 3]])?;
/// let mut scene = Scene::new();
/// scene.add_mesh(mesh)?;
/// scene.build(&BuildOptions::default())?;
/// let info = scene.info()?;
/// assert_eq!((info.triangles, info.invalid_triangles), (2, 1));
/// assert_eq!(info.axis_aligned_triangles, 1);
/// assert!(info.bytes_total >= info.bytes_triangles + info.bytes_nodes + info.bytes_references);
/// # Ok::<(), kdray::Error>(())
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SceneInfo {
    /// Triangles as added, including invalid ones.
    pub triangles: u64,
    /// Degenerate or non-finite triangles: kept in the id space, never hit.
    pub invalid_triangles: u64,
    /// Triangles in a plane `x`, `y` or `z` = const (those the TRIACCEL_PLUECKER kernel takes
    /// its cheaper path for).
    pub axis_aligned_triangles: u64,
    /// kd-tree nodes, inner and leaves.
    pub nodes: u64,
    /// kd-tree leaves.
    pub leaves: u64,
    /// Triangle slots in the leaves (a triangle straddling a split counts in each side).
    pub references: u64,
    /// Depth of the deepest leaf.
    pub max_depth: u32,
    /// The test the scene was built for.
    pub intersector: Intersector,
    /// Bytes of the per-triangle records: 48 per valid triangle for the two TriAccel tests, 44
    /// (the vertices, or a vertex and two edges, and the ids) for WATERTIGHT and MOLLER_TRUMBORE,
    /// and the unused records of blocks: with the wide BVH, TRIACCEL_PLUECKER's records are
    /// stored in blocks of four that single rays test at once, each leaf starting a block (a few
    /// percent more; Bunny 1.5 bytes per triangle), and every intersector's array is rounded up
    /// to 16 bytes.
    pub bytes_triangles: u64,
    /// Bytes of the nodes: the kd-tree's (8 each), the wide BVH's (112 each) and the instances'
    /// hierarchy's, of the structures the scene has.
    pub bytes_nodes: u64,
    /// Bytes of the kd-tree's leaves' triangle references (0 without a kd-tree).
    pub bytes_references: u64,
    /// All memory the scene holds: the above plus its copies of the meshes.
    pub bytes_total: u64,
    /// Wall-clock time of the last build.
    pub build_seconds: f64,
    /// SAH cost of the kd-tree, in the build's cost units (0 without a kd-tree).
    pub sah_cost: f32,
    /// The build the scene got: [`BuildQuality::High`] or [`BuildQuality::Fast`], or
    /// [`BuildQuality::Refit`] where it refit the build before (a refit with nothing to refit
    /// says `Fast`).
    pub quality: BuildQuality,
    /// The structures the scene holds ([`BuildOptions::structures`]).
    pub structures: StructureSet,
    /// Bytes of the kd-tree: its nodes and references (0 without one).
    pub bytes_kd_tree: u64,
    /// Bytes of the wide BVH's nodes (0 without one).
    pub bytes_wide_bvh: u64,
    /// Instances ([`Scene::add_instance`]); their scenes' memory is not counted here (it is
    /// shared), their records and the hierarchy over them are (in `bytes_nodes`).
    pub instances: u64,
}

/// What a build produces; immutable, shared by all tracing threads.
#[derive(Debug)]
pub(crate) struct Accel {
    pub(crate) prims: Prims,
    /// The meshes the records were built from (the scene's, shared): what the hit tests read
    /// beside a record ([`Context`]).
    pub(crate) meshes: Arc<Vec<Mesh>>,
    pub(crate) structures: Structures,
    pub(crate) options: BuildOptions,
    pub(crate) info: SceneInfo,
    /// The scene's instances and the hierarchy over them, when it has any.
    pub(crate) instances: Option<Instances>,
}

/// The scene's per-triangle records: one array, of the chosen intersector's type.
pub(crate) type Prims = Records;

/// `$body` with `$p` bound to the records of `$x` (an [`Accel`]), instantiated
/// for each record type: one match per call, then the generic traversal of that intersector.
macro_rules! with_prims {
    ($x:expr, $p:ident => $body:expr) => {
        with_records!($x.prims_ref(), $p => $body)
    };
}

impl Accel {
    #[inline(always)]
    fn prims_ref(&self) -> &Prims {
        &self.prims
    }
}

/// `$body` with `$h` bound to the hooks a call on `$scene` with ray mask `$mask` needs
/// ([`MeshHooks::for_call`]): [`NoHooks`] when no mesh has a filter or is hidden from the rays,
/// so that such calls run the traversal compiled without them.
/// The traversal with hooks is compiled out of line ([`hooked`]), so that calls without them
/// run the code they ran before hooks existed, plus one test.
macro_rules! with_hooks {
    ($scene:expr, $mask:expr, $occlusion:expr, $h:ident => $body:expr) => {
        match $scene.hooks.for_call($mask, $occlusion) {
            None => {
                let $h = NoHooks;
                $body
            }
            Some($h) => hooked(|| $body),
        }
    };
}

/// The instances of `a` (a scene that has some), checked current ([`Instances::check`]).
fn current_instances(a: &Accel) -> Result<&Instances> {
    let inst = a
        .instances
        .as_ref()
        .expect("called for a scene with instances");
    inst.check()?;
    Ok(inst)
}

/// `f()`, not inlined into its caller (see [`with_hooks`]).
#[inline(never)]
#[cold]
fn hooked<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// A scene: meshes, and once built, the acceleration structure over them.
///
/// Add meshes, [`build`](Scene::build), then trace: a built scene is immutable (`&self`) and may
/// be traced from any number of threads at once. Adding a mesh makes it unbuilt again.
///
/// ```
/// use kdray::{BuildOptions, ErrorKind, Mesh, Ray, Scene};
/// let quad = Mesh::new(
///     &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
///     &[[0, 1, 2], [0, 2, 3]],
/// )?;
/// let mut scene = Scene::new();
/// assert_eq!(scene.add_mesh(quad)?, 0);
/// let ray = Ray::new([0.25, 0.75, -1.0], [0.0, 0.0, 1.0]);
/// // Not built yet: tracing is an error.
/// assert_eq!(scene.intersect1(&ray, 0).unwrap_err().kind(), ErrorKind::InvalidState);
/// scene.build(&BuildOptions::default())?;
/// let hit = scene.intersect1(&ray, 0)?;
/// assert_eq!((hit.geom_id, hit.prim_id, hit.t), (0, 1, 1.0));
/// // Tracing from several threads at once.
/// std::thread::scope(|s| {
///     for _ in 0..2 {
///         s.spawn(|| assert!(scene.occluded1(&ray, 0).unwrap()));
///     }
/// });
/// # Ok::<(), kdray::Error>(())
/// ```
#[derive(Debug, Default)]
pub struct Scene {
    /// By id; an instance holds its id with an empty mesh. Shared with the build, whose hit
    /// tests read the corners of triangles near an edge ([`Accel::meshes`]).
    meshes: Arc<Vec<Mesh>>,
    /// Shared with the scenes that instance this one (through `published`).
    accel: Option<Arc<Accel>>,
    /// Read at trace time: setting them leaves a built scene built. Shared with the scenes that
    /// instance this one (through `published`), inside whose instances they apply.
    hooks: Arc<MeshHooks>,
    /// The instances, by increasing id.
    instances: Vec<InstanceDef>,
    /// The build as the scenes that instance this one see it.
    published: Arc<Published>,
    /// The build before the vertices moved (only they, since), without its meshes: what a
    /// [`BuildQuality::Refit`] starts from.
    previous: Option<Arc<Accel>>,
}

impl Drop for Scene {
    fn drop(&mut self) {
        // The scenes that instance this one find out at their next trace or build.
        self.published.publish(None);
    }
}

impl Scene {
    /// An empty, unbuilt scene.
    pub fn new() -> Scene {
        Scene::default()
    }

    /// Adds a mesh; returns its id (0, 1, 2, ... in call order), which hits report as
    /// [`Hit::geom_id`]. The scene becomes unbuilt. On error nothing is added.
    ///
    /// ```
    /// use kdray::{Mesh, Scene};
    /// let mut scene = Scene::new();
    /// let tri = Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?;
    /// assert_eq!(scene.add_mesh(tri.clone())?, 0);
    /// assert_eq!(scene.add_mesh(tri)?, 1);
    /// assert!(!scene.is_built());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn add_mesh(&mut self, mesh: Mesh) -> Result<u32> {
        if self.meshes.len() >= INVALID_ID as usize {
            return Err(Error::invalid_argument("too many meshes"));
        }
        self.unbuild();
        let meshes = self.meshes_mut()?;
        meshes
            .try_reserve(1)
            .map_err(|_| Error::out_of_memory("the mesh list"))?;
        meshes.push(mesh);
        Ok(meshes.len() as u32 - 1)
    }

    /// Loads every shape of a Wavefront OBJ file (polygons triangulated) as one mesh; returns its
    /// id. A file that cannot be opened or read is [`ErrorKind::Io`]; one whose content is wrong
    /// is [`ErrorKind::Parse`], with the line (and the byte offset of bytes that are not UTF-8
    /// text) and what was expected there. A file without a triangle that can be hit (empty,
    /// vertices without faces, only degenerate faces) is [`ErrorKind::Parse`] as well. The
    /// message names the path.
    ///
    /// ```
    /// let path = std::env::temp_dir().join("kdray-doc-add-obj.obj");
    /// std::fs::write(&path, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
    /// let mut scene = kdray::Scene::new();
    /// let id = scene.add_obj(&path)?;
    /// assert_eq!(scene.meshes()[id as usize].triangle_count(), 2);
    /// let e = scene.add_obj("/no/such/file.obj").unwrap_err();
    /// assert_eq!(e.kind(), kdray::ErrorKind::Io);
    /// assert!(e.message().contains("/no/such/file.obj"));
    /// # std::fs::remove_file(&path).ok();
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn add_obj(&mut self, path: impl AsRef<Path>) -> Result<u32> {
        let mesh = obj::load_obj(path)?;
        self.add_mesh(mesh)
    }

    /// Replaces the vertex positions of mesh `geom_id` in place (an animation frame): as many
    /// vertices as the mesh has, its triangles unchanged. The scene becomes unbuilt until the
    /// next [`Scene::build`] (with [`BuildQuality::Refit`] or [`BuildQuality::Fast`] for a
    /// rebuild every frame); until then it keeps the memory of its last build for a refit (a
    /// build of another quality lets it go first). On error
    /// ([`ErrorKind::InvalidArgument`]: an unknown id, another vertex count, a mesh of shared
    /// buffers, whose vertices are the caller's: see [`Scene::set_shared_buffers`]) nothing
    /// changes.
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// let mut v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    /// let mut scene = Scene::new();
    /// let id = scene.add_mesh(Mesh::new(&v, &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// let ray = Ray::new([0.25, 0.25, -1.0], [0.0, 0.0, 1.0]);
    /// assert_eq!(scene.intersect1(&ray, 0)?.t, 1.0);
    /// for p in &mut v {
    ///     p[2] = 1.0; // the triangle moves to z = 1
    /// }
    /// scene.update_vertices(id, &v)?;
    /// assert!(!scene.is_built());
    /// scene.build(&BuildOptions::default())?;
    /// assert_eq!(scene.intersect1(&ray, 0)?.t, 2.0);
    /// assert!(scene.update_vertices(id, &v[..2]).is_err());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn update_vertices(&mut self, geom_id: u32, vertices: &[[f32; 3]]) -> Result<()> {
        self.update_vertices_strided(geom_id, vertices.as_flattened(), vertices.len(), 3)
    }

    /// As [`Scene::update_vertices`], from vertices `stride` floats apart (the C ABI's layout).
    pub fn update_vertices_strided(
        &mut self,
        geom_id: u32,
        vertices: &[f32],
        vertex_count: usize,
        stride: usize,
    ) -> Result<()> {
        self.triangle_mesh(geom_id)?
            .check_vertices_strided(vertices, vertex_count, stride)?;
        self.unbuild_moved();
        self.meshes_mut()?[geom_id as usize].set_vertices_strided(vertices, vertex_count, stride)
    }

    /// Makes mesh `geom_id` read `buffers` ([`Mesh::shared`]): after the caller changed the
    /// contents of its shared buffers (pass them again), or to move the mesh onto others (an
    /// animation's next frame in another array, or a copied mesh onto the caller's buffers).
    /// They must have as many vertices and triangles as the mesh; their indices are checked.
    /// The scene becomes unbuilt until the next [`Scene::build`]. On error
    /// ([`ErrorKind::InvalidArgument`]: an unknown id, other counts;
    /// [`ErrorKind::InvalidGeometry`]: an index out of range) nothing changes.
    pub fn set_shared_buffers(
        &mut self,
        geom_id: u32,
        buffers: Arc<dyn MeshBuffers>,
    ) -> Result<()> {
        let mesh = self.triangle_mesh(geom_id)?;
        let counts = |v: usize, t: usize| format!("{v} vertices and {t} triangles");
        let (had, has) = (
            counts(mesh.vertex_count(), mesh.triangle_count()),
            counts(buffers.vertex_count(), buffers.triangle_count()),
        );
        if had != has {
            return Err(Error::invalid_argument(format!(
                "mesh {geom_id} has {had}; the buffers have {has}"
            )));
        }
        let shared = Mesh::shared(buffers)?;
        self.unbuild_moved();
        self.meshes_mut()?[geom_id as usize] = shared;
        Ok(())
    }

    /// Mesh `geom_id`, or the error naming an id that is an instance or no mesh.
    fn triangle_mesh(&self, geom_id: u32) -> Result<&Mesh> {
        let n = self.meshes.len();
        if self.is_instance(geom_id) {
            return Err(Error::invalid_argument(format!(
                "geom_id {geom_id} is an instance, not a mesh"
            )));
        }
        self.meshes.get(geom_id as usize).ok_or_else(|| {
            Error::invalid_argument(format!(
                "geom_id {geom_id} is not a mesh (the scene has {n})"
            ))
        })
    }

    /// The meshes, to change after [`Scene::unbuild`]: the build shares them no more, unless
    /// scenes that instance this one still hold it (until they are built again); they are then
    /// copied. Only that copy can fail (out of memory), leaving the scene unbuilt and its
    /// meshes as they were.
    fn meshes_mut(&mut self) -> Result<&mut Vec<Mesh>> {
        if Arc::get_mut(&mut self.meshes).is_none() {
            let mut copy = try_vec::<Mesh>(self.meshes.len(), "the mesh list")?;
            for m in self.meshes.iter() {
                copy.push(m.try_clone()?);
            }
            self.meshes = Arc::new(copy);
        }
        Ok(Arc::get_mut(&mut self.meshes).expect("the meshes were just made unique"))
    }

    /// Sets the visibility mask of mesh `geom_id` (every bit by default): a ray of a call whose
    /// mask ([`TraceArgs::mask`]) shares no bit with it goes through the mesh as if it were not
    /// there, in every path, inside the scene's instances too. A built scene stays built; the
    /// scenes that instance it must be built again. An unknown id is
    /// [`ErrorKind::InvalidArgument`].
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene, TraceArgs};
    /// let tri = |z: f32| Mesh::new(&[[0.0, 0.0, z], [1.0, 0.0, z], [0.0, 1.0, z]], &[[0, 1, 2]]);
    /// let mut scene = Scene::new();
    /// let near = scene.add_mesh(tri(1.0)?)?;
    /// let far = scene.add_mesh(tri(2.0)?)?;
    /// scene.build(&BuildOptions::default())?;
    /// scene.set_mesh_mask(near, 0b10)?; // e.g. seen by shadow rays only
    /// let ray = Ray::new([0.25, 0.25, 0.0], [0.0, 0.0, 1.0]);
    /// assert_eq!(scene.intersect1(&ray, 0)?.geom_id, near);
    /// assert_eq!(scene.intersect1(&ray, TraceArgs::default().with_mask(0b01))?.geom_id, far);
    /// assert!(scene.set_mesh_mask(7, 1).is_err());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn set_mesh_mask(&mut self, geom_id: u32, mask: u32) -> Result<()> {
        self.check_mesh(geom_id)?;
        Arc::make_mut(&mut self.hooks).set_mask(geom_id, mask)?;
        self.republish();
        Ok(())
    }

    /// The visibility mask of mesh `geom_id` ([`Scene::set_mesh_mask`]).
    pub fn mesh_mask(&self, geom_id: u32) -> Result<u32> {
        self.check_mesh(geom_id)?;
        Ok(self.hooks.mask(geom_id))
    }

    /// Sets (or with `None` removes) the intersection filter of mesh `geom_id`: every hit a
    /// trace call finds on the mesh, before the ray takes it, is given to `filter` as a
    /// [`Candidate`](crate::Candidate); `false` rejects it (the traversal goes on as if the
    /// triangle were not there), `true` takes it (in an occlusion call: the ray is blocked).
    /// Every path calls it: single rays, packets (`ray_index` = lane), streams (`ray_index` =
    /// index), closest hit and occlusion. A candidate is a hit closer than the ray's closest
    /// so far: a filter that rejects every hit sees every triangle the ray crosses (all hits
    /// along a ray), possibly one more than once (a triangle in several cells of the kd-tree).
    /// It runs on the tracing thread, from any number of threads at once, and may trace the
    /// scene but not change it. A built scene stays built; the scenes that instance it, in
    /// whose instances the filter runs too (told the instance as `inst_id`), must be built
    /// again. An unknown id is [`ErrorKind::InvalidArgument`].
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// use std::sync::Arc;
    /// let quad = Mesh::new(
    ///     &[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]],
    ///     &[[0, 1, 2], [0, 2, 3]],
    /// )?;
    /// let mut scene = Scene::new();
    /// let id = scene.add_mesh(quad)?;
    /// scene.build(&BuildOptions::default())?;
    /// // An alpha cut-out: the half of the quad with x > 0.5 is transparent.
    /// scene.set_mesh_filter(id, Some(Arc::new(|c: &kdray::Candidate| {
    ///     c.org[0] + c.t * c.dir[0] <= 0.5
    /// })))?;
    /// let down = |x: f32| Ray::new([x, 0.3, 0.0], [0.0, 0.0, 1.0]);
    /// assert!(scene.intersect1(&down(0.25), 0)?.is_hit());
    /// assert!(!scene.intersect1(&down(0.75), 0)?.is_hit());
    /// assert!(!scene.occluded1(&down(0.75), 0)?);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn set_mesh_filter(&mut self, geom_id: u32, filter: Option<Filter>) -> Result<()> {
        self.check_mesh(geom_id)?;
        if self.is_instance(geom_id) && filter.is_some() {
            return Err(Error::invalid_argument(format!(
                "geom_id {geom_id} is an instance: filters are set on the meshes of the scene it \
                 instances, and apply inside its instances"
            )));
        }
        Arc::make_mut(&mut self.hooks).set_filter(geom_id, filter)?;
        self.republish();
        Ok(())
    }

    /// Publishes the build again with the current masks and filters: the scenes that instance
    /// this one trace them inside their instances, and are built again to take them (as after
    /// any change of this scene).
    fn republish(&self) {
        if let Some(accel) = &self.accel {
            self.published.publish(Some(Snapshot {
                accel: accel.clone(),
                hooks: self.hooks.clone(),
            }));
        }
    }

    /// Adds an instance of the built scene `child` under the affine transform `transform` (3x4,
    /// row-major: `x' = m[0] x + m[1] y + m[2] z + m[3]`, then `y'`, `z'`; from the child's
    /// space to this scene's); returns its id, from the same counter as the meshes' ids. Hits in
    /// it report the instance's id as [`Hit::inst_id`] and the child's mesh and triangle ids.
    /// The scene becomes unbuilt; its next [`Scene::build`] takes the child's build as it is
    /// then. Instances are one level deep: a child with instances of its own is refused
    /// ([`ErrorKind::InvalidArgument`]), and so is a transform with a value that is not finite
    /// or without an inverse; an unbuilt child is [`ErrorKind::InvalidState`]. Rebuilding,
    /// changing or dropping the child later makes this scene's trace calls and build fail with
    /// [`ErrorKind::InvalidState`] until it is built again (with a child that is built); setting
    /// a mask or a filter on the child is such a change. The child's masks and filters apply in
    /// the instance: a ray's mask is tested against this scene's mask for the instance's id
    /// (which hides the whole instance) and against the mask of each of the child's meshes, and
    /// the child's filters see the candidates in the instance with its id as
    /// [`Candidate::inst_id`](crate::Candidate::inst_id), the ray moved into the child's space.
    /// On error nothing changes.
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// let mut tree = Scene::new();
    /// tree.add_mesh(Mesh::new(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// tree.build(&BuildOptions::default())?;
    /// let mut forest = Scene::new();
    /// let moved = [1.0, 0.0, 0.0, 10.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 5.0]; // by (10, 0, 5)
    /// let inst = forest.add_instance(&tree, &moved)?;
    /// forest.build(&BuildOptions::default())?;
    /// let hit = forest.intersect1(&Ray::new([10.25, 0.25, 0.0], [0.0, 0.0, 1.0]), 0)?;
    /// assert_eq!((hit.inst_id, hit.geom_id, hit.prim_id, hit.t), (inst, 0, 0, 5.0));
    /// // Changing the child: the forest refuses to trace until it is built again.
    /// tree.build(&BuildOptions::default())?;
    /// assert!(forest.intersect1(&Ray::new([0.0; 3], [0.0, 0.0, 1.0]), 0).is_err());
    /// forest.build(&BuildOptions::default())?;
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn add_instance(&mut self, child: &Scene, transform: &[f32; 12]) -> Result<u32> {
        let transform = Transform::new(transform)?;
        let built = child.accel().map_err(|_| {
            Error::new(
                ErrorKind::InvalidState,
                "the scene to instance is not built: build it first",
            )
        })?;
        if built.instances.is_some() || !child.instances.is_empty() {
            return Err(Error::invalid_argument(
                "the scene to instance has instances of its own (instances are one level deep)",
            ));
        }
        if self.meshes.len() >= INVALID_ID as usize {
            return Err(Error::invalid_argument("too many meshes and instances"));
        }
        self.instances
            .try_reserve(1)
            .map_err(|_| Error::out_of_memory("the instance list"))?;
        let geom_id = self.add_mesh(Mesh::default())?;
        self.instances.push(InstanceDef {
            geom_id,
            child: child.published.clone(),
            transform,
        });
        Ok(geom_id)
    }

    /// Whether `geom_id` is an instance ([`Scene::add_instance`]).
    pub fn is_instance(&self, geom_id: u32) -> bool {
        self.instances
            .binary_search_by_key(&geom_id, |d| d.geom_id)
            .is_ok()
    }

    /// No build any more: what a change of the meshes or instances makes of the scene.
    fn unbuild(&mut self) {
        self.previous = None;
        if self.accel.take().is_some() {
            self.published.publish(None);
        }
    }

    /// No build any more, after vertices moved: the build is kept for a refit
    /// ([`BuildQuality::Refit`]), without its hold on the meshes, so that changing them copies
    /// nothing (unless a scene that instances this one holds the build too).
    fn unbuild_moved(&mut self) {
        let Some(mut accel) = self.accel.take() else {
            return;
        };
        self.published.publish(None);
        if let Some(a) = Arc::get_mut(&mut accel) {
            a.meshes = Arc::default();
        }
        self.previous = Some(accel);
    }

    fn check_mesh(&self, geom_id: u32) -> Result<()> {
        if (geom_id as usize) < self.meshes.len() {
            return Ok(());
        }
        Err(Error::invalid_argument(format!(
            "geom_id {geom_id} is not a mesh (the scene has {})",
            self.meshes.len()
        )))
    }

    /// The meshes, indexed by their id.
    pub fn meshes(&self) -> &[Mesh] {
        &self.meshes
    }

    /// Whether the scene can be traced: built, and no mesh added since.
    pub fn is_built(&self) -> bool {
        self.accel.is_some()
    }

    /// Builds (or rebuilds) the acceleration structure. On error (invalid options,
    /// [`ErrorKind::OutOfMemory`]) the scene is unchanged: a scene built before stays built.
    /// A scene without triangles builds fine and never hits.
    ///
    /// ```
    /// use kdray::{BuildOptions, Scene};
    /// let mut scene = Scene::new();
    /// scene.build(&BuildOptions::default())?;
    /// let bad = BuildOptions { threads: 100_000, ..BuildOptions::default() };
    /// assert!(scene.build(&bad).unwrap_err().message().contains("threads"));
    /// assert!(scene.is_built());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn build(&mut self, options: &BuildOptions) -> Result<()> {
        self.build_with_progress(options, &mut |_| {})
    }

    /// As [`Scene::build`], calling `progress` with a monotone fraction ending at 1, from the
    /// calling thread.
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// let mut seen = Vec::new();
    /// scene.build_with_progress(&BuildOptions::default(), &mut |f| seen.push(f))?;
    /// assert!(seen.windows(2).all(|w| w[0] <= w[1]));
    /// assert_eq!(seen.last(), Some(&1.0));
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn build_with_progress(
        &mut self,
        options: &BuildOptions,
        progress: &mut dyn FnMut(f32),
    ) -> Result<()> {
        options.validate()?;
        // A KDRAY_ISA this CPU cannot run refuses here, before anything is traced with it.
        crate::kernels::dispatch::isa()?;
        // So does a KDRAY_BUILD_QUALITY that names no build.
        BuildQuality::from_env()?;
        // And a KDRAY_STRUCTURES that names no structure.
        StructureSet::from_env()?;
        let start = Instant::now();
        // The instanced scenes' current builds, checked before the long part.
        let instances = Instances::build(&self.instances)?;
        let cell = Progress::new();
        let meshes = &self.meshes;
        // Only a refit reads the build before the vertices moved, and gives it back if it fails;
        // another build lets it go first, so that it does not add to the build's peak.
        let refit = options.quality == BuildQuality::Refit;
        if !refit {
            self.previous = None;
        }
        let previous = &mut self.previous;
        let mut job = || {
            if refit {
                build::refit_or_build(previous, meshes.clone(), options, &cell)
            } else {
                build::build_accel(meshes.clone(), options, &cell)
            }
        };
        // The build runs on its own thread (and rayon's pool below it) so that the callback is
        // only ever called here, on the caller's thread, as the C contract promises.
        let caller = std::thread::current();
        let result = std::thread::scope(|s| {
            // Builder::spawn_scoped, not Scope::spawn: a thread that cannot be had (no memory
            // for its stack) is an error to report, not a panic.
            let spawned = std::thread::Builder::new().spawn_scoped(s, || -> Result<Accel> {
                let _wake = WakeOnDrop(caller.clone());
                if options.threads == 0 {
                    job()
                } else {
                    let pool = build_pool(options.threads as usize)?;
                    pool.install(job)
                }
            });
            let worker = match spawned {
                Ok(w) => w,
                Err(e) => {
                    return Ok(Err(Error::new(
                        ErrorKind::OutOfMemory,
                        format!("cannot start the build thread: {e}"),
                    )));
                }
            };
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
        // A build replaces the one before the vertices moved.
        self.previous = None;
        accel.info.build_seconds = start.elapsed().as_secs_f64();
        accel.instances = instances;
        if let Some(i) = &accel.instances {
            accel.info.instances = i.len() as u64;
            accel.info.bytes_total += i.bytes() as u64;
            accel.info.bytes_nodes += i.bytes() as u64;
        }
        self.accel = Some(Arc::new(accel));
        self.republish();
        Ok(())
    }

    /// Figures of the built scene ([`SceneInfo`]); [`ErrorKind::InvalidState`] if unbuilt.
    pub fn info(&self) -> Result<SceneInfo> {
        Ok(self.accel()?.info)
    }

    /// `(geom_id, prim_id)` of every valid triangle in the order ties are broken in: at equal
    /// `t` the triangle listed first wins. The build fixes this order (the kd-tree's walk
    /// order, or the wide BVH's leaf order, so that neighbouring triangles share cache lines);
    /// it is the same for every path, ISA and build thread count. For tests that check the traversal against a brute force.
    #[doc(hidden)]
    pub fn tie_order(&self) -> Result<Vec<(u32, u32)>> {
        let a = self.accel()?;
        Ok(with_prims!(a, p => p
            .iter()
            .filter(|r| !crate::wide::is_padding(r))
            .map(|r| (r.geom_id(), r.prim_id()))
            .collect()))
    }

    pub(crate) fn accel(&self) -> Result<&Accel> {
        self.accel.as_deref().ok_or_else(|| {
            Error::new(
                ErrorKind::InvalidState,
                "the scene is not built: call kdr_scene_build (Scene::build) first",
            )
        })
    }

    /// Closest hit in the closed interval `[tnear, tfar]`; [`Hit::MISS`] (`geom_id` =
    /// [`INVALID_ID`]) on a miss. Triangles are two-sided. An invalid ray ([`Ray::is_valid`])
    /// misses. `trace_flags`: [`flags`] bits; unknown bits are [`ErrorKind::InvalidArgument`].
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene, INVALID_ID};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// // From behind: two-sided, and ng follows cross(v1 - v0, v2 - v0) = +z.
    /// let hit = scene.intersect1(&Ray::new([0.25, 0.25, 2.0], [0.0, 0.0, -1.0]), 0)?;
    /// assert_eq!(hit.t, 2.0);
    /// assert!((hit.u - 0.25).abs() < 1e-6 && (hit.v - 0.25).abs() < 1e-6);
    /// assert!(hit.ng[2] > 0.0);
    /// // tfar is inclusive; just short of the triangle is a miss.
    /// let mut r = Ray::new([0.25, 0.25, 2.0], [0.0, 0.0, -1.0]);
    /// r.tfar = 1.5;
    /// assert_eq!(scene.intersect1(&r, 0)?.geom_id, INVALID_ID);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn intersect1(&self, ray: &Ray, args: impl Into<TraceArgs>) -> Result<Hit> {
        self.intersect1_compiled(ray, args.into())
    }

    /// [`Scene::intersect1`] compiled once, here: a caller in another crate calls it
    /// instead of compiling the kernels into itself again.
    fn intersect1_compiled(&self, ray: &Ray, args: TraceArgs) -> Result<Hit> {
        let mut hit = Hit::MISS;
        self.intersect1_inline(ray, args, |h| hit = h)?;
        Ok(hit)
    }

    /// The body of [`Scene::intersect1`], inlined into the C entry points: the hit is handed
    /// to `out` where it is made (a miss, or a record's hit), so that a C caller's is written
    /// from registers, not assembled on the stack and copied.
    #[inline(always)]
    pub(crate) fn intersect1_inline(
        &self,
        ray: &Ray,
        args: TraceArgs,
        out: impl FnOnce(Hit),
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        if let Some(inst) = &a.instances {
            return hooked(|| {
                inst.check()?;
                let mut best = Hit::MISS;
                with_hooks!(self, args.mask, false, h => best = a.intersect1(ray, h));
                inst.intersect1(ray, args.mask, &mut best, &|g| self.hidden(args.mask, g));
                out(best);
                Ok(())
            });
        }
        with_hooks!(self, args.mask, false, h => a.intersect1_to(ray, h, out));
        Ok(())
    }

    /// Whether anything lies on the ray within `[tnear, tfar]` (any hit, the cheaper query for
    /// shadow rays).
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// assert!(scene.occluded1(&Ray::new([0.2, 0.2, -1.0], [0.0, 0.0, 1.0]), 0)?);
    /// assert!(!scene.occluded1(&Ray::new([0.9, 0.9, -1.0], [0.0, 0.0, 1.0]), 0)?);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn occluded1(&self, ray: &Ray, args: impl Into<TraceArgs>) -> Result<bool> {
        self.occluded1_compiled(ray, args.into())
    }

    /// [`Scene::occluded1`] compiled once, here: a caller in another crate calls it
    /// instead of compiling the kernels into itself again.
    fn occluded1_compiled(&self, ray: &Ray, args: TraceArgs) -> Result<bool> {
        self.occluded1_inline(ray, args)
    }

    /// The body of [`Scene::occluded1`], inlined into the C entry points.
    #[inline(always)]
    pub(crate) fn occluded1_inline(&self, ray: &Ray, args: TraceArgs) -> Result<bool> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        if let Some(inst) = &a.instances {
            return hooked(|| {
                inst.check()?;
                Ok(with_hooks!(self, args.mask, true, h => a.occluded1(ray, h))
                    || inst.occluded1(ray, args.mask, &|g| self.hidden(args.mask, g)))
            });
        }
        Ok(with_hooks!(self, args.mask, true, h => a.occluded1(ray, h)))
    }

    /// 16 rays; lanes with `valid[i] == false` are neither read nor written. Each active lane
    /// gets the hit [`Scene::intersect1`] gives for its ray.
    ///
    /// ```
    /// use kdray::{BuildOptions, HitPacket16, Mesh, Ray, RayPacket16, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// // A 4x4 tile of parallel rays over [0, 1)^2.
    /// let mut rays = RayPacket16::default();
    /// for i in 0..16 {
    ///     let (x, y) = ((i % 4) as f32 / 4.0 + 0.1, (i / 4) as f32 / 4.0 + 0.1);
    ///     rays.set(i, &Ray::new([x, y, -1.0], [0.0, 0.0, 1.0]));
    /// }
    /// let mut valid = [true; 16];
    /// valid[15] = false;
    /// let mut hits = HitPacket16::default();
    /// scene.intersect16(&valid, &rays, &mut hits, 0)?;
    /// for i in 0..15 {
    ///     assert_eq!(hits.get(i), scene.intersect1(&rays.get(i), 0)?);
    /// }
    /// assert!(hits.get(0).is_hit() && !hits.get(14).is_hit());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn intersect16(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        hits: &mut HitPacket16,
        args: impl Into<TraceArgs>,
    ) -> Result<()> {
        self.intersect16_compiled(valid, rays, hits, args.into())
    }

    /// [`Scene::intersect16`] compiled once, here: a caller in another crate calls it
    /// instead of compiling the kernels into itself again.
    fn intersect16_compiled(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        hits: &mut HitPacket16,
        args: TraceArgs,
    ) -> Result<()> {
        self.intersect16_inline(valid, rays, hits, args)
    }

    /// The body of [`Scene::intersect16`], inlined into the C entry points.
    #[inline(always)]
    pub(crate) fn intersect16_inline(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        hits: &mut HitPacket16,
        args: TraceArgs,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        let lanes = lane_bits(valid);
        if a.instances.is_some() {
            return hooked(|| self.intersect16_instanced(a, rays, lanes, args, 0, hits));
        }
        let opts = a.opts(args.flags);
        // One match for the whole packet: the write-back then knows the record type.
        with_prims!(a, p => {
            let mut h = packet::PacketHits::default();
            with_hooks!(self, args.mask, false, hk => {
                packet::intersect16(&a.structures, p, rays, lanes, opts, hk, &mut h)
            });
            write_back(p, &h, lanes, hits);
        });
        Ok(())
    }

    /// [`Scene::intersect16`] of a scene with instances: its own triangles, then the instances;
    /// filters number the lanes from `base`.
    fn intersect16_instanced(
        &self,
        a: &Accel,
        rays: &RayPacket16,
        lanes: u32,
        args: TraceArgs,
        base: usize,
        hits: &mut HitPacket16,
    ) -> Result<()> {
        let inst = current_instances(a)?;
        let opts = a.opts(args.flags);
        with_prims!(a, p => {
            let mut h = packet::PacketHits::default();
            with_hooks!(self, args.mask, false, hk => {
                packet::intersect16(&a.structures, p, rays, lanes, opts, hk.based(base), &mut h)
            });
            write_back(p, &h, lanes, hits);
        });
        let hidden = |g| self.hidden(args.mask, g);
        let lane_rays = LaneRays {
            mask: args.mask,
            base,
            hidden: &hidden,
        };
        inst.intersect16(rays, lanes, opts.mailbox, hits, lane_rays);
        Ok(())
    }

    /// [`Scene::occluded16`] of a scene with instances, as [`Scene::intersect16_instanced`].
    fn occluded16_instanced(
        &self,
        a: &Accel,
        rays: &RayPacket16,
        lanes: u32,
        args: TraceArgs,
        base: usize,
    ) -> Result<u32> {
        let inst = current_instances(a)?;
        let opts = a.opts(args.flags);
        let own = with_prims!(a, p => with_hooks!(self, args.mask, true, h => {
            packet::occluded16(&a.structures, p, rays, lanes, opts, h.based(base))
        }));
        let hidden = |g| self.hidden(args.mask, g);
        let lane_rays = LaneRays {
            mask: args.mask,
            base,
            hidden: &hidden,
        };
        Ok(own | inst.occluded16(rays, lanes & !own, opts.mailbox, lane_rays))
    }

    /// Whether the mask of mesh or instance `geom_id` hides it from a call with ray mask `mask`.
    fn hidden(&self, mask: u32, geom_id: u32) -> bool {
        self.hooks.hides(geom_id, mask)
    }

    /// 16 occlusion rays; lanes with `valid[i] == false` are neither read nor written.
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, RayPacket16, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// let mut rays = RayPacket16::default();
    /// rays.set(0, &Ray::new([0.1, 0.1, -1.0], [0.0, 0.0, 1.0]));
    /// rays.set(1, &Ray::new([0.9, 0.9, -1.0], [0.0, 0.0, 1.0]));
    /// let valid = std::array::from_fn(|i| i < 2);
    /// let mut occluded = [false; 16];
    /// scene.occluded16(&valid, &rays, &mut occluded, 0)?;
    /// assert_eq!(occluded[..2], [true, false]);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn occluded16(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        occluded: &mut [bool; 16],
        args: impl Into<TraceArgs>,
    ) -> Result<()> {
        self.occluded16_compiled(valid, rays, occluded, args.into())
    }

    /// [`Scene::occluded16`] compiled once, here: a caller in another crate calls it
    /// instead of compiling the kernels into itself again.
    fn occluded16_compiled(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        occluded: &mut [bool; 16],
        args: TraceArgs,
    ) -> Result<()> {
        self.occluded16_inline(valid, rays, occluded, args)
    }

    /// The body of [`Scene::occluded16`], inlined into the C entry points.
    #[inline(always)]
    pub(crate) fn occluded16_inline(
        &self,
        valid: &[bool; 16],
        rays: &RayPacket16,
        occluded: &mut [bool; 16],
        args: TraceArgs,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        let lanes = lane_bits(valid);
        let opts = a.opts(args.flags);
        let blocked = if a.instances.is_some() {
            hooked(|| self.occluded16_instanced(a, rays, lanes, args, 0))?
        } else {
            with_prims!(a, p => with_hooks!(self, args.mask, true, h => {
                packet::occluded16(&a.structures, p, rays, lanes, opts, h)
            }))
        };
        for i in (0..16).filter(|&i| valid[i]) {
            occluded[i] = blocked & (1 << i) != 0;
        }
        Ok(())
    }

    /// Any number of rays, in any order (neighbours are assumed coherent, e.g. one 4x4 tile
    /// after another); `hits` must be as long as `rays`. Same hits as [`Scene::intersect1`].
    ///
    /// ```
    /// use kdray::{BuildOptions, Hit, Mesh, Ray, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// let rays: Vec<Ray> = (0..100)
    ///     .map(|i| Ray::new([(i as f32 + 0.5) / 100.0, 0.25, -1.0], [0.0, 0.0, 1.0]))
    ///     .collect();
    /// let mut hits = vec![Hit::MISS; rays.len()];
    /// scene.intersect_stream(&rays, &mut hits, 0)?;
    /// // Those with x + 0.25 <= 1 hit the triangle.
    /// assert_eq!(hits.iter().filter(|h| h.is_hit()).count(), 75);
    /// assert!(scene.intersect_stream(&rays, &mut hits[..10], 0).is_err());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn intersect_stream(
        &self,
        rays: &[Ray],
        hits: &mut [Hit],
        args: impl Into<TraceArgs>,
    ) -> Result<()> {
        self.intersect_stream_compiled(rays, hits, args.into())
    }

    /// [`Scene::intersect_stream`] compiled once, here: a caller in another crate calls it
    /// instead of compiling the kernels into itself again.
    fn intersect_stream_compiled(
        &self,
        rays: &[Ray],
        hits: &mut [Hit],
        args: TraceArgs,
    ) -> Result<()> {
        self.intersect_stream_inline(rays, hits, args)
    }

    /// The body of [`Scene::intersect_stream`], inlined into the C entry points.
    #[inline(always)]
    pub(crate) fn intersect_stream_inline(
        &self,
        rays: &[Ray],
        hits: &mut [Hit],
        args: TraceArgs,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        check_lengths(rays.len(), hits.len())?;
        if a.instances.is_some() {
            return hooked(|| {
                for (k, (rc, hc)) in rays.chunks(16).zip(hits.chunks_mut(16)).enumerate() {
                    let (packet, valid) = RayPacket16::from_rays(rc);
                    let mut h = HitPacket16::default();
                    let lanes = lane_bits(&valid);
                    self.intersect16_instanced(a, &packet, lanes, args, 16 * k, &mut h)?;
                    for (i, out) in hc.iter_mut().enumerate() {
                        *out = h.get(i);
                    }
                }
                Ok(())
            });
        }
        let opts = a.opts(args.flags);
        let emit = &mut |i: usize, h: Option<traverse::KernelHit>| {
            hits[i] = match h {
                Some((t, u, v, id)) => a.hit_record(t, u, v, id),
                None => Hit::MISS,
            }
        };
        with_prims!(a, p => with_hooks!(self, args.mask, false, h => {
            stream::intersect(&a.structures, p, rays, opts, h, emit)
        }));
        Ok(())
    }

    /// Occlusion for any number of rays; `occluded` must be as long as `rays`.
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// let rays = [
    ///     Ray::new([0.1, 0.1, -1.0], [0.0, 0.0, 1.0]),
    ///     Ray::new([0.1, 0.1, -1.0], [0.0, 0.0, -1.0]),
    /// ];
    /// let mut occluded = [false; 2];
    /// scene.occluded_stream(&rays, &mut occluded, 0)?;
    /// assert_eq!(occluded, [true, false]);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn occluded_stream(
        &self,
        rays: &[Ray],
        occluded: &mut [bool],
        args: impl Into<TraceArgs>,
    ) -> Result<()> {
        self.occluded_stream_compiled(rays, occluded, args.into())
    }

    /// [`Scene::occluded_stream`], compiled here once (as [`Scene::intersect1_compiled`]).
    fn occluded_stream_compiled(
        &self,
        rays: &[Ray],
        occluded: &mut [bool],
        args: TraceArgs,
    ) -> Result<()> {
        self.occluded_stream_from(rays, occluded, args, 0)
    }

    /// As [`Scene::occluded_stream`], for the part of a longer stream that starts at its ray
    /// `first` (the index filters are told is `first + i`).
    #[inline(always)]
    pub(crate) fn occluded_stream_from(
        &self,
        rays: &[Ray],
        occluded: &mut [bool],
        args: TraceArgs,
        first: usize,
    ) -> Result<()> {
        let a = self.accel()?;
        check_flags(args.flags)?;
        check_lengths(rays.len(), occluded.len())?;
        if a.instances.is_some() {
            return hooked(|| {
                for (k, (rc, oc)) in rays.chunks(16).zip(occluded.chunks_mut(16)).enumerate() {
                    let (packet, valid) = RayPacket16::from_rays(rc);
                    let lanes = lane_bits(&valid);
                    let base = first + 16 * k;
                    let b = self.occluded16_instanced(a, &packet, lanes, args, base)?;
                    for (i, out) in oc.iter_mut().enumerate() {
                        *out = b >> i & 1 != 0;
                    }
                }
                Ok(())
            });
        }
        let opts = a.opts(args.flags);
        let emit = &mut |i: usize, o: bool| occluded[i] = o;
        with_prims!(a, p => with_hooks!(self, args.mask, true, h => {
            stream::occluded(&a.structures, p, rays, opts, h.based(first), emit)
        }));
        Ok(())
    }
}

/// The rayon pool for builds with `threads` threads. The last one made is kept for the next
/// build: starting threads costs time on every rebuild, and Rust aborts the process when memory
/// for a new thread's bookkeeping cannot be had, so a rebuild that reuses the pool stays
/// able to answer `OutOfMemory` instead.
fn build_pool(threads: usize) -> Result<std::sync::Arc<rayon::ThreadPool>> {
    use std::sync::{Arc, Mutex};
    static LAST: Mutex<Option<(usize, Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    let mut last = LAST.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((n, pool)) = last.as_ref()
        && *n == threads
    {
        return Ok(pool.clone());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::new(ErrorKind::OutOfMemory, format!("thread pool: {e}")))?;
    let pool = Arc::new(pool);
    *last = Some((threads, pool.clone()));
    Ok(pool)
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
    #[inline(always)]
    pub(crate) fn intersect1<H: Hooks>(&self, ray: &Ray, hooks: H) -> Hit {
        let mut hit = Hit::MISS;
        self.intersect1_to(ray, hooks, |h| hit = h);
        hit
    }

    /// The closest hit on `ray`, handed to `out` (see [`Scene::intersect1_inline`]).
    #[inline(always)]
    pub(crate) fn intersect1_to<H: Hooks>(&self, ray: &Ray, hooks: H, out: impl FnOnce(Hit)) {
        let (s, cx) = (&self.structures, &self.context());
        match with_prims!(self, p => traverse::trace1::<_, H, false>(s, p, ray, cx, hooks)) {
            Some((t, u, v, id)) => out(self.hit_record(t, u, v, id)),
            None => out(Hit::MISS),
        }
    }

    #[inline(always)]
    pub(crate) fn occluded1<H: Hooks>(&self, ray: &Ray, hooks: H) -> bool {
        let (s, cx) = (&self.structures, &self.context());
        with_prims!(self, p => traverse::trace1::<_, H, true>(s, p, ray, cx, hooks)).is_some()
    }

    /// The closest hits of the lanes `lanes` of `rays` into `out` (the others left as they
    /// are), with `hooks`: an instanced scene traced from the scene that instances it.
    pub(crate) fn intersect16_lanes<H: Hooks>(
        &self,
        rays: &RayPacket16,
        lanes: u32,
        mailbox: bool,
        hooks: H,
        out: &mut HitPacket16,
    ) {
        let opts = packet::Opts {
            cx: self.context(),
            mailbox,
        };
        with_prims!(self, p => {
            let mut h = packet::PacketHits::default();
            packet::intersect16(&self.structures, p, rays, lanes, opts, hooks, &mut h);
            write_back(p, &h, lanes, out);
        });
    }

    /// The lanes of `lanes` blocked, as [`Accel::intersect16_lanes`].
    pub(crate) fn occluded16_lanes<H: Hooks>(
        &self,
        rays: &RayPacket16,
        lanes: u32,
        mailbox: bool,
        hooks: H,
    ) -> u32 {
        let opts = packet::Opts {
            cx: self.context(),
            mailbox,
        };
        with_prims!(self, p => packet::occluded16(&self.structures, p, rays, lanes, opts, hooks))
    }

    /// What the hit tests read beside the records.
    #[inline(always)]
    pub(crate) fn context(&self) -> Context<'_> {
        Context {
            meshes: &self.meshes,
            bounds: self.structures.bounds,
            axis_aligned_path: self.options.axis_aligned_path,
        }
    }

    /// The traversal switches for a call with `trace_flags` (already checked).
    #[inline]
    pub(crate) fn opts(&self, trace_flags: u32) -> packet::Opts<'_> {
        packet::Opts {
            cx: self.context(),
            mailbox: trace_flags & flags::MAILBOX != 0 && trace_flags & flags::NO_MAILBOX == 0,
        }
    }

    /// The user-facing hit from the kernel's `(t, u, v, record index)`.
    #[inline(always)]
    pub(crate) fn hit_record(&self, t: f32, u: f32, v: f32, id: u32) -> Hit {
        with_prims!(self, p => record(p, t, u, v, id))
    }
}

/// The user-facing hit from the kernel's `(t, u, v, record index)`.
#[inline(always)]
fn record<P: Primitive>(p: &Blocks<P>, t: f32, u: f32, v: f32, id: u32) -> Hit {
    let tri = p.get(id as usize);
    let (u, v) = crate::kernels::primitive::onto_triangle(u, v);
    Hit {
        t,
        u,
        v,
        ng: tri.normal(),
        prim_id: tri.prim_id(),
        geom_id: tri.geom_id(),
        inst_id: INVALID_ID,
    }
}

/// The lanes `lanes` of a packet's kernel hits into `out`. A whole packet (the usual call) starts
/// from 16 misses, written as whole arrays, and then visits only its hits.
#[inline]
fn write_back(
    p: &Blocks<impl Primitive>,
    h: &packet::PacketHits,
    lanes: u32,
    out: &mut HitPacket16,
) {
    let mut hits = 0u32;
    for i in 0..16 {
        hits |= ((h.id[i] != NO_HIT) as u32) << i;
    }
    hits &= lanes;
    let mut b = if lanes == 0xFFFF {
        *out = HitPacket16::default();
        hits
    } else {
        lanes
    };
    while b != 0 {
        let i = b.trailing_zeros() as usize;
        b &= b - 1;
        let hit = if hits >> i & 1 != 0 {
            record(p, h.t[i], h.u[i], h.v[i], h.id[i])
        } else {
            Hit::MISS
        };
        out.set(i, &hit);
    }
}

#[cfg(test)]
mod size_tests {
    /// A build ends in `Arc::new(accel)`, an allocation that cannot report failure: it stays below
    /// the size from which the out-of-memory sweep (`tests/oom.rs`) refuses allocations, which
    /// every fallible allocation of a build is above.
    #[test]
    fn the_shared_build_is_a_small_allocation() {
        assert!(std::mem::size_of::<super::Accel>() < 1024);
    }
}
