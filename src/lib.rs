//! # kdray
//!
//! A ray-triangle kernel library after Shevtsov, Soupikov and Kapustin, "Ray-Triangle
//! Intersection Algorithm for Modern CPU Architectures" (GraphiCon 2007): triangles precomputed
//! into 48-byte TriAccel records, a branch-free Plücker/barycentric hit test, an SAH kd-tree, and
//! 16-ray packets, behind a C ABI (`include/kdray.h`) and a safe Rust API.
//!
//! ```
//! use kdray::{Scene, Mesh, BuildOptions, Ray};
//! let mesh = Mesh::new(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0, 1, 2]])?;
//! let mut scene = Scene::new();
//! let geom = scene.add_mesh(mesh)?;
//! scene.build(&BuildOptions::default())?;
//! let hit = scene.intersect1(&Ray::new([0.25, 0.25, -1.0], [0.0, 0.0, 1.0]), 0)?;
//! assert_eq!((hit.geom_id, hit.prim_id), (geom, 0));
//! assert!((hit.t - 1.0).abs() < 1e-6);
//! # Ok::<(), kdray::Error>(())
//! ```
//!
//! Layers, bottom up: [`geometry`] (mesh input and validation, OBJ, TriAccel), [`kdtree`]
//! (nodes and the SAH build), [`kernels`] (the hit tests over SIMD lanes), [`traverse`]
//! (single rays, packets, streams), [`scene`] (this API), and `ffi` (the C boundary).

pub mod accel;
mod build;
pub mod error;
pub mod ffi;
pub mod geometry;
pub mod instance;
pub mod kdtree;
pub mod kernels;
pub mod offset;
pub mod ray;
pub mod reference;
pub mod scene;
pub mod traverse;
pub mod wide;

#[cfg(test)]
mod test_rng;

pub use error::{Error, ErrorKind, Result};
pub use geometry::{Mesh, MeshBuffers};
pub use offset::offset_ray_origin;
pub use ray::{Candidate, Hit, HitPacket16, INVALID_ID, Ray, RayPacket16, TraceArgs, flags};
pub use scene::{BuildOptions, BuildQuality, Intersector, Scene, SceneInfo, StructureSet};
pub use traverse::hooks::Filter;

/// The README's Rust examples, run as doctests.
#[cfg(doctest)]
#[doc = concat!("```\n", include_str!("../examples/masks.rs"), "\n```")]
pub struct ReadmeMasks;

/// See [`ReadmeMasks`].
#[cfg(doctest)]
#[doc = concat!("```\n", include_str!("../examples/instances.rs"), "\n```")]
pub struct ReadmeInstances;
