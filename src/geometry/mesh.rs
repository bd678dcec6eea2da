//! Triangle meshes as the user hands them in: copied, or the caller's own buffers read in place
//! ([`MeshBuffers`]); validated, and classified.
//!
//! Validation is all-or-nothing: an out-of-range index rejects the whole mesh (when it is added,
//! and for shared buffers, which may change, again at each build). Degenerate
//! triangles (zero area, or a non-finite vertex) are *not* an error: a scanned model may well
//! contain a few, and renderers index hits by the position of a triangle in their own buffer, so
//! they keep their id and are only never hit.

use crate::error::{Error, Result, try_copy, try_vec};
use glam::Vec3;
use std::any::Any;
use std::sync::Arc;

/// An indexed triangle mesh: a copy the scene owns ([`Mesh::new`], [`Mesh::from_strided`]) or
/// the caller's buffers, shared ([`Mesh::shared`]).
#[derive(Clone, Default)]
pub struct Mesh {
    storage: Storage,
}

/// Where a mesh's vertices and triangles are.
#[derive(Clone)]
enum Storage {
    /// The scene's own copy.
    Owned {
        vertices: Vec<[f32; 3]>,
        triangles: Vec<[u32; 3]>,
    },
    /// The caller's buffers, read in place; their counts, read once when the mesh was made.
    Shared {
        buffers: Arc<dyn MeshBuffers>,
        vertex_count: usize,
        triangle_count: usize,
    },
}

impl Default for Storage {
    fn default() -> Storage {
        Storage::Owned {
            vertices: Vec::new(),
            triangles: Vec::new(),
        }
    }
}

impl std::fmt::Debug for Mesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mesh")
            .field("shared", &self.is_shared())
            .field("vertex_count", &self.vertex_count())
            .field("triangle_count", &self.triangle_count())
            .finish()
    }
}

/// A mesh's vertices and triangles kept by the caller and read in place (shared buffers, as
/// Embree's `rtcSetSharedGeometryBuffer`): a scene reads them when it builds and when a hit test
/// decides a ray near an edge from the triangle's corners, and never copies them.
///
/// The rule, for whoever implements this: `vertex_count` and `triangle_count` never change;
/// the contents may change only while no scene holding the mesh builds or traces (change
/// them, tell the scene with [`crate::Scene::set_shared_buffers`], build). A scene that reads
/// contents other than those it was built from still reads them safely, but its hits are
/// undefined. Indices are checked at every build; an index past the vertices read at trace
/// time (changed after the build) makes its triangle miss.
///
/// ```
/// use kdray::{BuildOptions, Mesh, MeshBuffers, Ray, Scene};
/// use std::sync::Arc;
///
/// /// A renderer's own mesh storage.
/// struct Quad {
///     positions: Vec<[f32; 3]>,
///     faces: Vec<[u32; 3]>,
/// }
///
/// impl MeshBuffers for Quad {
///     fn vertex_count(&self) -> usize {
///         self.positions.len()
///     }
///     fn triangle_count(&self) -> usize {
///         self.faces.len()
///     }
///     fn vertex(&self, i: usize) -> [f32; 3] {
///         self.positions[i]
///     }
///     fn indices(&self, t: usize) -> [u32; 3] {
///         self.faces[t]
///     }
/// }
///
/// let quad = Arc::new(Quad {
///     positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
///     faces: vec![[0, 1, 2], [0, 2, 3]],
/// });
/// let mut scene = Scene::new();
/// scene.add_mesh(Mesh::shared(quad.clone())?)?;
/// scene.build(&BuildOptions::default())?;
/// let hit = scene.intersect1(&Ray::new([0.25, 0.5, 1.0], [0.0, 0.0, -1.0]), 0)?;
/// assert_eq!((hit.t, hit.prim_id), (1.0, 1));
/// // The scene holds no copy of the quad.
/// assert_eq!(scene.meshes()[0].bytes(), 0);
/// # Ok::<(), kdray::Error>(())
/// ```
pub trait MeshBuffers: Any + Send + Sync {
    /// How many vertices there are (read once, when the mesh is made).
    fn vertex_count(&self) -> usize;
    /// How many triangles there are (read once, when the mesh is made).
    fn triangle_count(&self) -> usize;
    /// Vertex `i` (`i < vertex_count()`).
    fn vertex(&self, i: usize) -> [f32; 3];
    /// The vertex indices of triangle `t` (`t < triangle_count()`).
    fn indices(&self, t: usize) -> [u32; 3];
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
        let triangle_count = indices.len() / 3;
        check_counts(vertex_count, triangle_count)?;
        check_indices(triangle_count, vertex_count, |t| {
            [indices[3 * t], indices[3 * t + 1], indices[3 * t + 2]]
        })?;
        let mut verts = try_vec(vertex_count, "mesh vertices")?;
        verts.extend((0..vertex_count).map(|i| {
            let b = i * stride;
            [vertices[b], vertices[b + 1], vertices[b + 2]]
        }));
        let mut tris = try_vec(triangle_count, "mesh indices")?;
        tris.extend(indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        Ok(Mesh {
            storage: Storage::Owned {
                vertices: verts,
                triangles: tris,
            },
        })
    }

    /// A mesh over the caller's `buffers`, read in place, never copied (see [`MeshBuffers`] for
    /// the rule they follow). Checked as [`Mesh::from_strided`] checks a copy: the counts, and
    /// every index (again at each build).
    pub fn shared(buffers: Arc<dyn MeshBuffers>) -> Result<Mesh> {
        let (vertex_count, triangle_count) = (buffers.vertex_count(), buffers.triangle_count());
        check_counts(vertex_count, triangle_count)?;
        let mesh = Mesh {
            storage: Storage::Shared {
                buffers,
                vertex_count,
                triangle_count,
            },
        };
        mesh.check_indices()?;
        Ok(mesh)
    }

    /// Whether the mesh reads the caller's buffers ([`Mesh::shared`]).
    pub fn is_shared(&self) -> bool {
        matches!(self.storage, Storage::Shared { .. })
    }

    /// The caller's buffers of a shared mesh.
    pub fn shared_buffers(&self) -> Option<&Arc<dyn MeshBuffers>> {
        match &self.storage {
            Storage::Shared { buffers, .. } => Some(buffers),
            Storage::Owned { .. } => None,
        }
    }

    /// Every index below the vertex count, or an error naming the first triangle that has
    /// one out of range. A copy was checked when it was made; shared buffers are checked
    /// again at each build, as they may have changed.
    pub(crate) fn check_indices(&self) -> Result<()> {
        match &self.storage {
            Storage::Owned { .. } => Ok(()),
            Storage::Shared {
                buffers,
                vertex_count,
                triangle_count,
            } => check_indices(*triangle_count, *vertex_count, |t| buffers.indices(t)),
        }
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
        let Storage::Owned { vertices: own, .. } = &mut self.storage else {
            unreachable!("checked: a shared mesh's vertices are the caller's")
        };
        for (i, v) in own.iter_mut().enumerate() {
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
        if self.is_shared() {
            return Err(Error::invalid_argument(
                "the mesh's vertices are the caller's shared buffers: change them there and \
                 hand them to the scene again (Scene::set_shared_buffers)",
            ));
        }
        if stride < 3 {
            return Err(Error::invalid_argument(format!(
                "vertex stride {stride} floats is below 3 (one xyz)"
            )));
        }
        if vertex_count != self.vertex_count() {
            return Err(Error::invalid_argument(format!(
                "vertex_count {vertex_count} differs from the mesh's {}",
                self.vertex_count()
            )));
        }
        check_strided(vertices, vertex_count, stride)
    }

    /// A copy (of a shared mesh: another view of the same buffers); out of memory is an error.
    pub fn try_clone(&self) -> Result<Mesh> {
        let storage = match &self.storage {
            Storage::Owned {
                vertices,
                triangles,
            } => Storage::Owned {
                vertices: try_copy(vertices, "mesh vertices")?,
                triangles: try_copy(triangles, "mesh indices")?,
            },
            shared => shared.clone(),
        };
        Ok(Mesh { storage })
    }

    pub fn vertex_count(&self) -> usize {
        match &self.storage {
            Storage::Owned { vertices, .. } => vertices.len(),
            Storage::Shared { vertex_count, .. } => *vertex_count,
        }
    }

    pub fn triangle_count(&self) -> usize {
        match &self.storage {
            Storage::Owned { triangles, .. } => triangles.len(),
            Storage::Shared { triangle_count, .. } => *triangle_count,
        }
    }

    /// The scene's copy of the vertices; `None` for a shared mesh (see [`Mesh::vertex`]).
    pub fn vertices(&self) -> Option<&[[f32; 3]]> {
        match &self.storage {
            Storage::Owned { vertices, .. } => Some(vertices),
            Storage::Shared { .. } => None,
        }
    }

    /// The scene's copy of the triangles; `None` for a shared mesh (see [`Mesh::indices`]).
    pub fn triangles(&self) -> Option<&[[u32; 3]]> {
        match &self.storage {
            Storage::Owned { triangles, .. } => Some(triangles),
            Storage::Shared { .. } => None,
        }
    }

    /// Vertex `i` (`i < vertex_count()`), wherever it is kept.
    pub fn vertex(&self, i: usize) -> [f32; 3] {
        match &self.storage {
            Storage::Owned { vertices, .. } => vertices[i],
            Storage::Shared { buffers, .. } => buffers.vertex(i),
        }
    }

    /// The vertex indices of triangle `t` (`t < triangle_count()`), wherever they are kept.
    pub fn indices(&self, t: usize) -> [u32; 3] {
        match &self.storage {
            Storage::Owned { triangles, .. } => triangles[t],
            Storage::Shared { buffers, .. } => buffers.indices(t),
        }
    }

    /// The three corners of triangle `i`. Of shared buffers whose indices changed after the
    /// build to one past the vertices, NaN corners: a triangle no test hits.
    #[inline]
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        match &self.storage {
            Storage::Owned {
                vertices,
                triangles,
            } => triangles[i].map(|k| Vec3::from(vertices[k as usize])),
            Storage::Shared {
                buffers,
                vertex_count,
                ..
            } => {
                let k = buffers.indices(i);
                if k.iter().any(|&k| k as usize >= *vertex_count) {
                    return [Vec3::NAN; 3];
                }
                k.map(|k| Vec3::from(buffers.vertex(k as usize)))
            }
        }
    }

    /// Bytes this mesh holds: its copies of the vertex and index data (none when shared).
    pub fn bytes(&self) -> usize {
        match &self.storage {
            Storage::Owned {
                vertices,
                triangles,
            } => vertices.capacity() * 12 + triangles.capacity() * 12,
            Storage::Shared { .. } => 0,
        }
    }
}

/// The counts a mesh may have: indices and ids are `u32`, and `u32::MAX` is "no triangle".
fn check_counts(vertex_count: usize, triangle_count: usize) -> Result<()> {
    if vertex_count > u32::MAX as usize {
        return Err(Error::invalid_argument(format!(
            "vertex_count {vertex_count} exceeds the u32 index range"
        )));
    }
    if triangle_count >= u32::MAX as usize {
        return Err(Error::invalid_argument(format!(
            "triangle_count {triangle_count} exceeds the u32 id range"
        )));
    }
    Ok(())
}

/// Every index of the `triangle_count` triangles `indices(t)` below `vertex_count`, or an
/// error naming the first out of range.
fn check_indices(
    triangle_count: usize,
    vertex_count: usize,
    indices: impl Fn(usize) -> [u32; 3],
) -> Result<()> {
    for t in 0..triangle_count {
        for i in indices(t) {
            if i as usize >= vertex_count {
                return Err(Error::invalid_geometry(format!(
                    "index {i} of triangle {t} is out of range (vertex_count {vertex_count})"
                )));
            }
        }
    }
    Ok(())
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
