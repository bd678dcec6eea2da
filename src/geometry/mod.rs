//! Geometry: mesh input and validation, OBJ loading, boxes, and the per-triangle precomputed
//! records the kernels read (TriAccel).

pub mod aabb;
pub mod mesh;
pub mod obj;
pub mod triaccel;

pub use aabb::Aabb;
pub use mesh::Mesh;
pub use triaccel::TriAccel;
