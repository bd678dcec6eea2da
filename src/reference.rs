//! A double-precision reference intersector: brute force over every triangle, for tests and
//! accuracy measurement. Not fast, not for rendering.

use crate::geometry::Mesh;
use glam::DVec3;

/// A reference hit, in double precision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefHit {
    pub t: f64,
    pub u: f64,
    pub v: f64,
    pub geom_id: u32,
    pub prim_id: u32,
}

/// Ray/triangle in double precision (Möller-Trumbore on f64 inputs; the f32 inputs convert
/// exactly, so the only rounding is f64's). Two-sided, closed interval.
pub fn intersect_triangle(
    org: [f32; 3],
    dir: [f32; 3],
    p: [[f32; 3]; 3],
    tnear: f64,
    tfar: f64,
) -> Option<(f64, f64, f64)> {
    let (t, u, v) = plane_hit(org, dir, p)?;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t >= tnear && t <= tfar).then_some((t, u, v))
}

/// Where the ray's line meets the triangle's plane, in double precision: `(t, u, v)` with the
/// barycentrics not clipped to the triangle (a miss by a margin has `min(u, v, 1 - u - v)`
/// clearly negative), `None` if the ray is parallel to the plane (or the triangle degenerate).
pub fn plane_hit(org: [f32; 3], dir: [f32; 3], p: [[f32; 3]; 3]) -> Option<(f64, f64, f64)> {
    let o = DVec3::from(org.map(f64::from));
    let d = DVec3::from(dir.map(f64::from));
    let v0 = DVec3::from(p[0].map(f64::from));
    let e0 = DVec3::from(p[1].map(f64::from)) - v0;
    let e1 = DVec3::from(p[2].map(f64::from)) - v0;
    let pv = d.cross(e1);
    let det = e0.dot(pv);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let s = o - v0;
    let u = s.dot(pv) / det;
    let q = s.cross(e0);
    let v = d.dot(q) / det;
    let t = e1.dot(q) / det;
    Some((t, u, v))
}

/// Whether the reference can hit a triangle, decided in double precision on its own (not with
/// the scene's `is_valid_triangle`, so that a valid triangle the scene wrongly drops shows as a
/// miss): finite corners and a non-zero normal in f64 (which cannot overflow for f32 corners,
/// and is zero for collinear corners up to f64 rounding).
///
/// The scene decides in f32 and also drops triangles whose f32 normal overflows (edges beyond
/// about 1e19) or underflows to zero (products of edge components below about 1e-45, e.g. edges
/// below about 1e-23): tests keep their triangles inside that range, where both agree.
pub fn is_valid(p: [[f32; 3]; 3]) -> bool {
    if !p.iter().flatten().all(|c| c.is_finite()) {
        return false;
    }
    let v = p.map(|c| DVec3::from(c.map(f64::from)));
    let n = (v[1] - v[0]).cross(v[2] - v[0]);
    n != DVec3::ZERO
}

/// Closest hit over all meshes (ties to the lower mesh, then triangle index), skipping
/// triangles that are degenerate in double precision ([`is_valid`]).
pub fn closest_hit(
    meshes: &[Mesh],
    org: [f32; 3],
    dir: [f32; 3],
    tnear: f32,
    tfar: f32,
) -> Option<RefHit> {
    let mut best: Option<RefHit> = None;
    for (g, m) in meshes.iter().enumerate() {
        for i in 0..m.triangle_count() {
            let p = m.triangle(i).map(|v| v.to_array());
            if !is_valid(p) {
                continue;
            }
            if let Some((t, u, v)) = intersect_triangle(org, dir, p, tnear as f64, tfar as f64)
                && best.is_none_or(|b| t < b.t)
            {
                best = Some(RefHit {
                    t,
                    u,
                    v,
                    geom_id: g as u32,
                    prim_id: i as u32,
                });
            }
        }
    }
    best
}

/// All hits of a ray, sorted by t: lets a test accept either of two hits within rounding.
/// Skips the triangles [`is_valid`] refuses.
pub fn all_hits(
    meshes: &[Mesh],
    org: [f32; 3],
    dir: [f32; 3],
    tnear: f32,
    tfar: f32,
) -> Vec<RefHit> {
    let mut v = Vec::new();
    for (g, m) in meshes.iter().enumerate() {
        for i in 0..m.triangle_count() {
            let p = m.triangle(i).map(|v| v.to_array());
            if !is_valid(p) {
                continue;
            }
            if let Some((t, u, vv)) = intersect_triangle(org, dir, p, tnear as f64, tfar as f64) {
                v.push(RefHit {
                    t,
                    u,
                    v: vv,
                    geom_id: g as u32,
                    prim_id: i as u32,
                });
            }
        }
    }
    v.sort_by(|a, b| a.t.total_cmp(&b.t));
    v
}
