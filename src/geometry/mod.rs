//! Geometry: mesh input and validation, OBJ loading, boxes, and the per-triangle precomputed
//! records the kernels read: the paper's TriAccel, Wald's projection TriAccel ([`ProjAccel`]),
//! and the vertex and edge records of the watertight and Möller-Trumbore tests.

pub mod aabb;
pub mod mesh;
pub mod obj;
pub mod projaccel;
pub mod triaccel;
pub mod triverts;

pub use aabb::Aabb;
pub use mesh::{Mesh, MeshBuffers};
pub use projaccel::ProjAccel;
pub use triaccel::TriAccel;
pub use triverts::{TriEdges, TriVerts};
