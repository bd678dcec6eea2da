//! Triangle meshes as the user hands them in: copied, validated, and classified.
//!
//! Validation is all-or-nothing: an out-of-range index rejects the whole mesh. Degenerate
//! triangles (zero area, or a non-finite vertex) are *not* an error: a scanned model may well
//! contain a few, and renderers index hits by the position of a triangle in their own buffer, so
//! they keep their id and are only never hit.

use crate::error::{Error, Result, try_vec};
use glam::Vec3;

/// An indexed triangle mesh, owned by the scene.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub(crate) vertices: Vec<[f32; 3]>,
    pub(crate) triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// A mesh from tightly packed `xyz` vertices and 3 indices per triangle.
    pub fn new(vertices: &[[f32; 3]], indices: &[[u32; 3]]) -> Result<Mesh> {
        let flat: &[f32] = vertices.as_flattened();
        let idx: &[u32] = indices.as_flattened();
        Mesh::from_strided(flat, vertices.len(), 3, idx)
    }

    /// A mesh from vertices `stride` floats apart (`stride >= 3`; the C ABI's byte stride / 4),
    /// `vertex_count` of them, the first at `vertices[0]`; `indices.len()` must be a multiple of 3.
    pub fn from_strided(
        vertices: &[f32],
        vertex_count: usize,
        stride: usize,
        indices: &[u32],
    ) -> Result<Mesh> {
        if stride < 3 {
            return Err(Error::invalid_argument(format!(
                "vertex stride {stride} floats is below 3 (one xyz)"
            )));
        }
        if !indices.len().is_multiple_of(3) {
            return Err(Error::invalid_argument(format!(
                "{} indices is not a whole number of triangles",
                indices.len()
            )));
        }
        check_strided(vertices, vertex_count, stride)?;
        if vertex_count > u32::MAX as usize {
            return Err(Error::invalid_argument(format!(
                "vertex_count {vertex_count} exceeds the u32 index range"
            )));
        }
        let triangle_count = indices.len() / 3;
        if triangle_count >= u32::MAX as usize {
            return Err(Error::invalid_argument(format!(
                "triangle_count {triangle_count} exceeds the u32 id range"
            )));
        }
        for (t, tri) in indices.chunks_exact(3).enumerate() {
            for &i in tri {
                if i as usize >= vertex_count {
                    return Err(Error::invalid_geometry(format!(
                        "index {i} of triangle {t} is out of range (vertex_count {vertex_count})"
                    )));
                }
            }
        }
        let mut verts = try_vec(vertex_count, "mesh vertices")?;
        verts.extend((0..vertex_count).map(|i| {
            let b = i * stride;
            [vertices[b], vertices[b + 1], vertices[b + 2]]
        }));
        let mut tris = try_vec(triangle_count, "mesh indices")?;
        tris.extend(indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        Ok(Mesh {
            vertices: verts,
            triangles: tris,
        })
    }

    /// Replaces the vertex positions in place (for animation): `vertex_count` vertices
    /// `stride` floats apart, as in [`Mesh::from_strided`], and as many as the mesh has; the
    /// triangles stay. Nothing is allocated; on error nothing changes.
    pub fn set_vertices_strided(
        &mut self,
        vertices: &[f32],
        vertex_count: usize,
        stride: usize,
    ) -> Result<()> {
        self.check_vertices_strided(vertices, vertex_count, stride)?;
        for (i, v) in self.vertices.iter_mut().enumerate() {
            let b = i * stride;
            *v = [vertices[b], vertices[b + 1], vertices[b + 2]];
        }
        Ok(())
    }

    /// The errors [`Mesh::set_vertices_strided`] would answer these vertices with, if any.
    pub fn check_vertices_strided(
        &self,
        vertices: &[f32],
        vertex_count: usize,
        stride: usize,
    ) -> Result<()> {
        if stride < 3 {
            return Err(Error::invalid_argument(format!(
                "vertex stride {stride} floats is below 3 (one xyz)"
            )));
        }
        if vertex_count != self.vertices.len() {
            return Err(Error::invalid_argument(format!(
                "vertex_count {vertex_count} differs from the mesh's {}",
                self.vertices.len()
            )));
        }
        check_strided(vertices, vertex_count, stride)
    }

    /// A copy; out of memory is an error.
    pub fn try_clone(&self) -> Result<Mesh> {
        let mut vertices = try_vec(self.vertices.len(), "mesh vertices")?;
        vertices.extend_from_slice(&self.vertices);
        let mut triangles = try_vec(self.triangles.len(), "mesh indices")?;
        triangles.extend_from_slice(&self.triangles);
        Ok(Mesh {
            vertices,
            triangles,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    pub fn vertices(&self) -> &[[f32; 3]] {
        &self.vertices
    }

    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The three corners of triangle `i`.
    #[inline]
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[i];
        [
            Vec3::from(self.vertices[a as usize]),
            Vec3::from(self.vertices[b as usize]),
            Vec3::from(self.vertices[c as usize]),
        ]
    }

    /// Bytes this mesh holds (its copies of the vertex and index data).
    pub fn bytes(&self) -> usize {
        self.vertices.capacity() * 12 + self.triangles.capacity() * 12
    }
}

/// A triangle that can be hit: finite corners and a non-zero normal in single precision.
#[inline]
pub fn is_valid_triangle(p: &[Vec3; 3]) -> bool {
    let finite = p.iter().all(|v| v.is_finite());
    if !finite {
        return false;
    }
    let n = (p[1] - p[0]).cross(p[2] - p[0]);
    n.is_finite() && n != Vec3::ZERO
}

/// Whether `vertices` holds `vertex_count` vertices `stride` floats apart (the last one's xyz).
fn check_strided(vertices: &[f32], vertex_count: usize, stride: usize) -> Result<()> {
    let needed = match vertex_count {
        0 => 0,
        n => (n - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(3))
            .ok_or_else(|| Error::invalid_argument("vertex_count * stride overflows"))?,
    };
    if vertices.len() < needed {
        return Err(Error::invalid_argument(format!(
            "vertex buffer holds {} floats, {vertex_count} vertices at stride {stride} need {needed}",
            vertices.len()
        )));
    }
    Ok(())
}
