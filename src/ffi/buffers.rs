//! A mesh's arrays as a C caller passed them to `kdr_scene_add_shared_triangles`: the scene
//! reads them in place ([`MeshBuffers`]) and never copies them.

use crate::geometry::MeshBuffers;

/// Vertices `stride` floats apart and three indices per triangle, at the caller's addresses.
pub(super) struct CallerBuffers {
    pub vertices: *const f32,
    pub vertex_count: usize,
    /// In floats (the C stride, in bytes, is a multiple of 4).
    pub stride: usize,
    /// The floats the vertices span: `(vertex_count - 1) * stride + 3`, or 0.
    pub floats: usize,
    pub indices: *const u32,
    pub triangle_count: usize,
}

// SAFETY: the arrays are only read, from whichever thread builds or traces; the contract of
// `kdr_scene_add_shared_triangles` has the caller keep them alive and leave them unchanged while
// any scene holding the mesh may build or trace, so concurrent reads see no writes.
unsafe impl Send for CallerBuffers {}
// SAFETY: as for Send: shared references only read.
unsafe impl Sync for CallerBuffers {}

impl MeshBuffers for CallerBuffers {
    fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    fn triangle_count(&self) -> usize {
        self.triangle_count
    }

    fn vertex(&self, i: usize) -> [f32; 3] {
        if i >= self.vertex_count {
            return [f32::NAN; 3];
        }
        // SAFETY: `i < vertex_count`, and the entry point checked that `vertices` is non-null,
        // aligned and spans `(vertex_count - 1) * stride + 3` floats, which the caller keeps
        // readable (its contract).
        unsafe {
            let p = self.vertices.add(i * self.stride);
            [p.read(), p.add(1).read(), p.add(2).read()]
        }
    }

    fn indices(&self, t: usize) -> [u32; 3] {
        if t >= self.triangle_count {
            return [u32::MAX; 3];
        }
        // SAFETY: `t < triangle_count`, and the entry point checked that `indices` is non-null,
        // aligned and spans `3 * triangle_count` values, which the caller keeps readable.
        unsafe {
            let p = self.indices.add(3 * t);
            [p.read(), p.add(1).read(), p.add(2).read()]
        }
    }
}
