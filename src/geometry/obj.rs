//! Wavefront OBJ input through `tobj`: every shape of a file becomes one mesh.
//!
//! The errors: a file that cannot be opened or read is [`ErrorKind::Io`]; anything wrong with
//! what it holds is [`ErrorKind::Parse`], with the line (and for bytes that are not UTF-8 text,
//! the byte offset) and what was expected there. A file that yields no triangle that can be hit
//! (empty, comments only, vertices without faces, only degenerate faces) is a parse error too,
//! the same for all of these. `tobj` says what is wrong but not where, so a light pass over
//! the lines (`scan`) checks the encoding, the records' shapes and the indices before `tobj`
//! reads the file; if `tobj` then fails on a number, the same pass run again with the numbers
//! read finds the line.

use super::mesh::{Mesh, is_valid_triangle};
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
    let rewind = |reader: &mut std::io::BufReader<std::fs::File>| {
        std::io::Seek::rewind(reader).map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("cannot read '{}': {e}", path.display()),
            )
        })
    };
    let summary = match scan(&mut reader, path, false) {
        Ok(s) => s,
        // The full scan reads the lines in the same order and checks more on each, so it stops
        // at the first bad line, which may come before the one the light pass found (a vertex
        // without its numbers before a face that uses it).
        Err(e) if e.kind() == ErrorKind::Parse => {
            rewind(&mut reader)?;
            scan(&mut reader, path, true)?;
            return Err(e);
        }
        Err(e) => return Err(e),
    };
    rewind(&mut reader)?;
    let loaded = tobj::load_obj_buf(&mut reader, &opts, |_| Err(tobj::LoadError::OpenFileFailed));
    let (models, _) = match loaded {
        Ok(m) => m,
        // The scan read every line as UTF-8 text a moment ago.
        Err(tobj::LoadError::ReadError) => {
            return Err(Error::new(
                ErrorKind::Io,
                format!(
                    "cannot read '{}' (a read error on the second pass: did the file change?)",
                    path.display()
                ),
            ));
        }
        Err(e) => {
            // A number tobj could not read: scan again, checking the numbers this time, for
            // the line and what was expected there (left out of the first pass, where parsing
            // every coordinate cost a third of a load).
            rewind(&mut reader)?;
            scan(&mut reader, path, true)?;
            return Err(Error::new(
                ErrorKind::Parse,
                format!("'{}' is not valid OBJ: {e}", path.display()),
            ));
        }
    };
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
    let mesh = Mesh::from_strided(&vertices, vertices.len() / 3, 3, &indices)
        .map_err(|e| Error::new(e.kind(), format!("'{}': {}", path.display(), e.message())))?;
    check_has_triangles(&mesh, &summary, path)?;
    Ok(mesh)
}

/// What [`scan`] saw: record counts and where they start, for the messages about files that hold
/// no triangle.
#[derive(Debug, Default)]
struct Summary {
    positions: u64,
    first_position_line: usize,
    /// `f` and `l` records.
    faces: u64,
    first_face_line: usize,
}

/// A file without a triangle that can be hit is refused, whatever the reason (no face records,
/// or faces that are all degenerate: zero area, non-finite corners, fewer than 3 vertices).
fn check_has_triangles(mesh: &Mesh, s: &Summary, path: &Path) -> Result<()> {
    let n = mesh.triangle_count();
    if (0..n).any(|i| is_valid_triangle(&mesh.triangle(i))) {
        return Ok(());
    }
    let count = |n: u64, one: &str, many: &str| match n {
        1 => format!("1 {one}"),
        n => format!("{n} {many}"),
    };
    let why = if s.faces > 0 {
        format!(
            "its {} (from {}, the first on line {}) {} degenerate (zero area, non-finite \
             corners, or fewer than 3 vertices)",
            count(n as u64, "triangle", "triangles"),
            count(s.faces, "face record", "face records"),
            s.first_face_line,
            if n == 1 { "is" } else { "are all" }
        )
    } else if s.positions > 0 {
        format!(
            "it has {} (the first on line {}) but no face ('f') records",
            count(s.positions, "vertex", "vertices"),
            s.first_position_line
        )
    } else {
        "it has no vertex ('v') or face ('f') records".to_string()
    };
    Err(Error::new(
        ErrorKind::Parse,
        format!("'{}' holds no triangle to trace: {why}", path.display()),
    ))
}

/// The line as quoted in a message: without its line break, at most 60 characters.
fn quote(line: &str) -> String {
    let line = line.trim();
    match line.char_indices().nth(60) {
        Some((cut, _)) => format!("'{}...'", &line[..cut]),
        None => format!("'{line}'"),
    }
}

/// One pass over the file's lines, before `tobj` parses it, refusing with the line and what was
/// expected everything `tobj` would refuse (and a little more that it would misread):
///
/// - bytes that are not UTF-8 text (`tobj`: a read error), by line and byte offset;
/// - `v` without three numbers, with a weight `w` that is not a non-zero number, or with a
///   colour that is not three numbers; `vt` without two numbers, `vn` without three;
/// - `f` and `l` records without vertices, or with a vertex that is not `v`, `v/vt`, `v//vn` or
///   `v/vt/vn` of integers; `usemtl` without a name;
/// - indices outside the file's position, texture or normal lists (0, relative indices reaching
///   before the first element, indices past the last): `tobj` turns such an index into a
///   `usize` near the top of its range and overflows computing an offset from it (a panic in
///   builds with overflow checks, a wrong texture coordinate read in others). Relative
///   (negative) indices count back from the elements read so far, positive ones may point
///   ahead, as in `tobj`. Texture and normal indices are checked although only positions are
///   kept;
/// - a face using vertex `n` when fewer than `n` vertices have a colour but some do (`tobj`
///   reads the colours by vertex number).
///
/// Without `numbers`, the numbers of `v`, `vt` and `vn` records are only counted, not read:
/// that pass runs before every load, the full one only once `tobj` has failed.
fn scan(reader: &mut impl std::io::BufRead, path: &Path, numbers: bool) -> Result<Summary> {
    const KINDS: [&str; 3] = ["position", "texture coordinate", "normal"];
    const PLURAL: [&str; 3] = ["positions", "texture coordinates", "normals"];
    let at = |line: usize, what: String| {
        Error::new(
            ErrorKind::Parse,
            format!("'{}' is not valid OBJ: line {line}: {what}", path.display()),
        )
    };
    let mut s = Summary::default();
    // Elements read so far, and the largest positive index seen (with its line), per kind, in
    // the faces not yet resolved: `tobj` resolves an object's faces when an `o` or `g` record
    // ends it (against the elements read by then), and the last object's at the end.
    let mut count = [0i128; 3];
    let mut ahead = [(0i128, 0usize); 3];
    let mut pending = false;
    let resolve = |ahead: &[(i128, usize); 3], count: &[i128; 3], until: &str| {
        for k in 0..3 {
            let (i, line) = ahead[k];
            if i > count[k] {
                return Err(at(
                    line,
                    format!(
                        "{} index {i} is out of range: the file has {} {}{until}",
                        KINDS[k], count[k], PLURAL[k]
                    ),
                ));
            }
        }
        Ok(())
    };
    // Vertices with a colour, and the largest 0-based position a face uses, with its line.
    let mut colored = 0i128;
    let mut first_colored_line = 0usize;
    let mut used = (-1i128, 0usize);
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    let mut offset = 0u64;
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
        let line = std::str::from_utf8(&buf).map_err(|e| {
            let bad = e.valid_up_to();
            at(
                line_no,
                format!(
                    "byte 0x{:02x} at byte offset {} (column {}) is not UTF-8 text; OBJ files \
                     are text",
                    buf[bad],
                    offset + bad as u64,
                    bad + 1
                ),
            )
        })?;
        offset += n as u64;
        let mut words = line.split_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        // `want` numbers after the keyword, for "v", "vt" and "vn".
        let read = |words: &mut std::str::SplitWhitespace, want: usize, form: &str| {
            for got in 0..want {
                match words.next() {
                    None => {
                        return Err(at(
                            line_no,
                            format!(
                                "expected {want} numbers ({form}), got {got}: {}",
                                quote(line)
                            ),
                        ));
                    }
                    Some(w) if w.parse::<f32>().is_err() => {
                        return Err(at(
                            line_no,
                            format!("'{w}' is not a number ({form} expected): {}", quote(line)),
                        ));
                    }
                    Some(_) => {}
                }
            }
            Ok(())
        };
        match keyword {
            // A vertex with a colour (6 numbers) is read in full: tobj would take a colour
            // that is not a number for a shorter one without a word.
            "v" if !numbers && words.clone().count() != 6 => {
                if count[0] == 0 {
                    s.first_position_line = line_no;
                }
                count[0] += 1;
                s.positions += 1;
            }
            "vt" | "vn" if !numbers => count[if keyword == "vt" { 1 } else { 2 }] += 1,
            "v" => {
                read(&mut words, 3, "v x y z")?;
                let rest: Vec<&str> = words.by_ref().take(4).collect();
                let form = "v x y z, then optionally a weight w or a colour r g b";
                match rest[..] {
                    [] => {}
                    [w] => match w.parse::<f32>() {
                        Ok(w) if w != 0.0 => {}
                        Ok(_) => {
                            return Err(at(
                                line_no,
                                format!("the weight w is 0 ({form}): {}", quote(line)),
                            ));
                        }
                        Err(_) => {
                            return Err(at(
                                line_no,
                                format!("'{w}' is not a number ({form}): {}", quote(line)),
                            ));
                        }
                    },
                    [_, _, _] => {
                        if let Some(c) = rest.iter().find(|c| c.parse::<f32>().is_err()) {
                            return Err(at(
                                line_no,
                                format!("'{c}' is not a number ({form}): {}", quote(line)),
                            ));
                        }
                        colored += 1;
                        if first_colored_line == 0 {
                            first_colored_line = line_no;
                        }
                    }
                    _ => {
                        return Err(at(
                            line_no,
                            format!(
                                "{} numbers after x y z ({form}): {}",
                                rest.len(),
                                quote(line)
                            ),
                        ));
                    }
                }
                if count[0] == 0 {
                    s.first_position_line = line_no;
                }
                count[0] += 1;
                s.positions += 1;
            }
            "vt" => {
                read(&mut words, 2, "vt u v")?;
                count[1] += 1;
            }
            "vn" => {
                read(&mut words, 3, "vn x y z")?;
                count[2] += 1;
            }
            "f" | "l" => {
                let what = if keyword == "f" { "a face" } else { "a line" };
                let form = "v, v/vt, v//vn or v/vt/vn, indices counting from 1";
                let mut corners = 0usize;
                for word in words {
                    corners += 1;
                    let mut parts = word.split('/');
                    for (k, x) in parts.by_ref().take(3).enumerate() {
                        if x.is_empty() {
                            if k == 0 {
                                return Err(at(
                                    line_no,
                                    format!(
                                        "vertex '{word}' of {what} has no position index ({form})"
                                    ),
                                ));
                            }
                            continue;
                        }
                        let Ok(i) = x.parse::<isize>() else {
                            return Err(at(
                                line_no,
                                format!(
                                    "'{x}' in vertex '{word}' of {what} is not an index ({form})"
                                ),
                            ));
                        };
                        let i = i as i128;
                        if i == 0 || (i < 0 && count[k] + i < 0) {
                            return Err(at(
                                line_no,
                                format!(
                                    "{} index {x} is out of range: {} {} read so far (indices \
                                     count from 1, negative ones back from the last read)",
                                    KINDS[k], count[k], PLURAL[k]
                                ),
                            ));
                        }
                        if i > ahead[k].0 {
                            ahead[k] = (i, line_no);
                        }
                        if k == 0 {
                            let p = if i > 0 { i - 1 } else { count[0] + i };
                            if p > used.0 {
                                used = (p, line_no);
                            }
                        }
                    }
                    if parts.any(|x| !x.is_empty()) {
                        return Err(at(
                            line_no,
                            format!("vertex '{word}' of {what} has more than 3 indices ({form})"),
                        ));
                    }
                }
                if corners == 0 {
                    return Err(at(
                        line_no,
                        format!("{what} ('{keyword}') lists no vertices ({form})"),
                    ));
                }
                if s.faces == 0 {
                    s.first_face_line = line_no;
                }
                s.faces += 1;
                pending = true;
            }
            "o" | "g" if pending => {
                let until = format!(
                    " before line {line_no}, where '{keyword}' ends the object whose faces use it"
                );
                resolve(&ahead, &count, &until)?;
                ahead = [(0, 0); 3];
                pending = false;
            }
            "usemtl" => {
                // tobj's own reading of the name.
                let raw = line.trim_end_matches(['\n', '\r']);
                if raw.split_once(' ').unwrap_or_default().1.trim().is_empty() {
                    return Err(at(
                        line_no,
                        format!("'usemtl' names no material: {}", quote(line)),
                    ));
                }
            }
            _ => {}
        }
    }
    resolve(&ahead, &count, "")?;
    if colored > 0 && used.0 >= colored {
        return Err(at(
            used.1,
            format!(
                "a face uses vertex {}, but only {colored} vertices have a colour (the first on \
                 line {first_colored_line}) and colours are read by vertex number: give every \
                 vertex a colour (v x y z r g b) or none",
                used.0 + 1
            ),
        ));
    }
    Ok(s)
}
