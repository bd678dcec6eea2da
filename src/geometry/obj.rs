//! Wavefront OBJ input through `tobj`: every shape of a file becomes one mesh.

use super::mesh::Mesh;
use crate::error::{Error, ErrorKind, Result};
use std::path::Path;

/// Loads every shape of an OBJ file as one mesh (polygons triangulated, materials ignored).
pub fn load_obj(path: impl AsRef<Path>) -> Result<Mesh> {
    let path = path.as_ref();
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ..Default::default()
    };
    // tobj reports a missing file and a malformed one through the same error type; tell them
    // apart up front so the status code says which.
    let file = std::fs::File::open(path).map_err(|e| {
        Error::new(
            ErrorKind::Io,
            format!("cannot open '{}': {e}", path.display()),
        )
    })?;
    let mut reader = std::io::BufReader::new(file);
    let (models, _) =
        tobj::load_obj_buf(&mut reader, &opts, |_| Err(tobj::LoadError::OpenFileFailed)).map_err(
            |e| match e {
                tobj::LoadError::ReadError => {
                    Error::new(ErrorKind::Io, format!("cannot read '{}'", path.display()))
                }
                e => Error::new(
                    ErrorKind::Parse,
                    format!("'{}' is not valid OBJ: {e}", path.display()),
                ),
            },
        )?;
    // Reserved fallibly: a file that describes more than memory holds is OutOfMemory, not an
    // abort of the host process.
    let oom = |_| Error::out_of_memory(&format!("the mesh of '{}'", path.display()));
    let mut vertices: Vec<f32> = Vec::new();
    vertices
        .try_reserve_exact(models.iter().map(|m| m.mesh.positions.len()).sum())
        .map_err(oom)?;
    let mut indices: Vec<u32> = Vec::new();
    indices
        .try_reserve_exact(models.iter().map(|m| m.mesh.indices.len()).sum())
        .map_err(oom)?;
    for m in &models {
        let base = (vertices.len() / 3) as u64;
        let mesh = &m.mesh;
        vertices.extend_from_slice(&mesh.positions);
        for &i in &mesh.indices {
            let g = base + i as u64;
            if g > u32::MAX as u64 {
                return Err(Error::new(
                    ErrorKind::InvalidGeometry,
                    format!(
                        "'{}' has more vertices than u32 indices can address",
                        path.display()
                    ),
                ));
            }
            indices.push(g as u32);
        }
    }
    if !vertices.len().is_multiple_of(3) {
        return Err(Error::new(
            ErrorKind::Parse,
            format!(
                "'{}' has a vertex with fewer than 3 coordinates",
                path.display()
            ),
        ));
    }
    Mesh::from_strided(&vertices, vertices.len() / 3, 3, &indices)
        .map_err(|e| Error::new(e.kind(), format!("'{}': {}", path.display(), e.message())))
}
