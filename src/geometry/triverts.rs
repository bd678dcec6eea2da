//! The records of the tests that work on the vertices themselves: [`TriVerts`] (the watertight
//! test: the three vertices, so that a vertex shared by two triangles is the very same floats in
//! both) and [`TriEdges`] (Möller-Trumbore: a vertex and the two edges from it).

use glam::Vec3;

/// The three vertices of a triangle and its ids: 44 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriVerts {
    pub v: [[f32; 3]; 3],
    pub prim_id: u32,
    pub geom_id: u32,
}

const _: () = assert!(std::mem::size_of::<TriVerts>() == 44);

/// `v0`, `e1 = v1 - v0`, `e2 = v2 - v0` (rounded once, to f32) and the ids: 44 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriEdges {
    pub v0: [f32; 3],
    pub e1: [f32; 3],
    pub e2: [f32; 3],
    pub prim_id: u32,
    pub geom_id: u32,
}

const _: () = assert!(std::mem::size_of::<TriEdges>() == 44);

impl TriVerts {
    /// `None` for a triangle of zero area or with non-finite vertices (in single precision).
    pub fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriVerts> {
        crate::geometry::mesh::is_valid_triangle(&p).then_some(TriVerts {
            v: p.map(|v| v.to_array()),
            prim_id,
            geom_id,
        })
    }

    pub fn corners(&self) -> [Vec3; 3] {
        self.v.map(Vec3::from)
    }
}

impl TriEdges {
    /// `None` for a triangle of zero area or with non-finite vertices or edges.
    pub fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriEdges> {
        if !crate::geometry::mesh::is_valid_triangle(&p) {
            return None;
        }
        let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
        // An edge can overflow f32 where the vertices do not (from -3e38 to 3e38).
        (e1.is_finite() && e2.is_finite()).then_some(TriEdges {
            v0: p[0].to_array(),
            e1: e1.to_array(),
            e2: e2.to_array(),
            prim_id,
            geom_id,
        })
    }
}

/// `cross(e1, e2)` in double precision, rounded: the geometric normal of the contract.
pub fn normal_of(e1: Vec3, e2: Vec3) -> [f32; 3] {
    e1.as_dvec3().cross(e2.as_dvec3()).as_vec3().to_array()
}
