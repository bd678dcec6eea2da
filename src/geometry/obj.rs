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
    check_indices(&mut reader, path)?;
    std::io::Seek::rewind(&mut reader).map_err(|e| {
        Error::new(
            ErrorKind::Io,
            format!("cannot read '{}': {e}", path.display()),
        )
    })?;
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

/// Refuses face and line records whose position, texture or normal indices point outside the
/// file's lists (0, relative indices reaching before the first element, indices past the last),
/// before `tobj` sees them: it turns such an index into a `usize` near the top of its range and
/// overflows computing an offset from it (a panic in builds with overflow checks, a wrong
/// texture coordinate read in others). Relative (negative) indices count back from the
/// elements read so far, positive ones may point ahead, as in `tobj`. Texture and normal
/// indices are checked although only positions are kept.
fn check_indices(reader: &mut impl std::io::BufRead, path: &Path) -> Result<()> {
    const KINDS: [&str; 3] = ["position", "texture coordinate", "normal"];
    // Elements read so far, and the largest positive index seen (with its line), per kind.
    let mut count = [0i128; 3];
    let mut ahead = [(0i128, 0usize); 3];
    let bad = |line: usize, what: &str, x: &str| {
        Error::new(
            ErrorKind::Parse,
            format!(
                "'{}' is not valid OBJ: line {line}: {what} index {x} is out of range",
                path.display()
            ),
        )
    };
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    loop {
        buf.clear();
        let n = reader.read_until(b'\n', &mut buf).map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("cannot read '{}': {e}", path.display()),
            )
        })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        // A line that is not UTF-8 is tobj's to refuse (as a read error).
        let Ok(line) = std::str::from_utf8(&buf) else {
            continue;
        };
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => count[0] += 1,
            Some("vt") => count[1] += 1,
            Some("vn") => count[2] += 1,
            Some("f") | Some("l") => {
                for word in words {
                    for (k, x) in word.split('/').take(3).enumerate() {
                        // Empty (v//vn) and unparsable components are tobj's to judge.
                        let Ok(i) = x.parse::<i128>() else { continue };
                        if i == 0 || (i < 0 && count[k] + i < 0) {
                            return Err(bad(line_no, KINDS[k], x));
                        }
                        if i > ahead[k].0 {
                            ahead[k] = (i, line_no);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    for k in 0..3 {
        let (i, line) = ahead[k];
        if i > count[k] {
            return Err(bad(line, KINDS[k], &i.to_string()));
        }
    }
    Ok(())
}
