//! "Perfect splits": the box of the part of a triangle inside a voxel (Sutherland-Hodgman of
//! the triangle against the voxel's six planes).
//!
//! Clipping runs in f64 and the result is rounded outward to f32, so the box never loses a piece
//! of the triangle to rounding, and huge coordinates cannot overflow. A triangle lying in a voxel
//! face keeps that coordinate exactly (interpolating between equal values is exact).

use crate::geometry::Aabb;
use glam::{DVec3, Vec3};

/// Up to 3 + 6 vertices: each plane adds at most one.
const MAX_VERTS: usize = 9;

/// The box of `tri` clipped to `vox`, or `None` when (in f64) nothing of it lies inside.
pub(super) fn clipped_box(tri: &[Vec3; 3], vox: &Aabb) -> Option<Aabb> {
    let tbox = Aabb::from_points(tri);
    if vox.min.cmple(tbox.min).all() && tbox.max.cmple(vox.max).all() {
        return Some(tbox);
    }
    let mut a = [DVec3::ZERO; MAX_VERTS];
    let mut b = [DVec3::ZERO; MAX_VERTS];
    for (d, s) in a.iter_mut().zip(tri) {
        *d = s.as_dvec3();
    }
    let mut n = 3;
    for axis in 0..3 {
        // Only the planes the triangle's box crosses can cut it.
        if tbox.min[axis] < vox.min[axis] {
            n = clip_plane(&a[..n], &mut b, axis, vox.min[axis] as f64, true);
            std::mem::swap(&mut a, &mut b);
        }
        if tbox.max[axis] > vox.max[axis] {
            n = clip_plane(&a[..n], &mut b, axis, vox.max[axis] as f64, false);
            std::mem::swap(&mut a, &mut b);
        }
        if n == 0 {
            return None;
        }
    }
    let (mut lo, mut hi) = (a[0], a[0]);
    for p in &a[1..n] {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let out = Aabb {
        min: Vec3::new(down(lo.x), down(lo.y), down(lo.z)),
        max: Vec3::new(up(hi.x), up(hi.y), up(hi.z)),
    }
    .intersection(*vox);
    (!out.is_empty()).then_some(out)
}

/// Keeps the part of the polygon `src` with `p[axis] >= c` (`keep_above`) or `<= c`.
fn clip_plane(
    src: &[DVec3],
    dst: &mut [DVec3; MAX_VERTS],
    axis: usize,
    c: f64,
    keep_above: bool,
) -> usize {
    let dist = |p: &DVec3| if keep_above { p[axis] - c } else { c - p[axis] };
    let mut n = 0;
    for i in 0..src.len() {
        let p = src[i];
        let q = src[(i + 1) % src.len()];
        let (dp, dq) = (dist(&p), dist(&q));
        if dp >= 0.0 {
            dst[n] = p;
            n += 1;
        }
        if (dp >= 0.0) != (dq >= 0.0) {
            // dp - dq is non-zero here: one is >= 0, the other < 0.
            let t = dp / (dp - dq);
            let mut x = p + (q - p) * t;
            x[axis] = c;
            if n < MAX_VERTS {
                dst[n] = x;
                n += 1;
            }
        }
    }
    n
}

/// Largest f32 <= x.
fn down(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) > x { step(f, false) } else { f }
}

/// Smallest f32 >= x.
fn up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x { step(f, true) } else { f }
}

/// The neighbouring f32 towards +inf (`up`) or -inf; `f` is finite or rounded-to-inf.
fn step(f: f32, towards_up: bool) -> f32 {
    if f.is_infinite() {
        return f;
    }
    if f == 0.0 {
        let tiny = f32::from_bits(1);
        return if towards_up { tiny } else { -tiny };
    }
    let b = f.to_bits();
    let away = (f > 0.0) == towards_up;
    f32::from_bits(if away { b + 1 } else { b - 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directed_rounding() {
        let x = 0.1f64;
        assert!((down(x) as f64) <= x && (up(x) as f64) >= x && down(x) < up(x));
        assert_eq!(down(1.0), 1.0);
        assert!(up(-0.1f64) as f64 >= -0.1);
        assert!(up(1e-50) > 0.0 && down(-1e-50) < 0.0);
    }

    #[test]
    fn clipping_keeps_the_inside() {
        let tri = [
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
        ];
        let vox = Aabb {
            min: Vec3::new(1.0, -1.0, -1.0),
            max: Vec3::new(3.0, 3.0, 1.0),
        };
        let b = clipped_box(&tri, &vox).unwrap();
        assert_eq!(b.min, Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(b.max, Vec3::new(2.0, 1.0, 0.0));
        let far = Aabb {
            min: Vec3::new(1.5, 1.5, -1.0),
            max: Vec3::new(3.0, 3.0, 1.0),
        };
        assert_eq!(clipped_box(&tri, &far), None);
        let huge = tri.map(|v| v * 1e38);
        let hv = Aabb {
            min: Vec3::new(1e38, -3e38, -1.0),
            max: Vec3::new(3e38, 3e38, 1.0),
        };
        let hb = clipped_box(&huge, &hv).unwrap();
        assert!(hb.min.is_finite() && hb.max.is_finite());
    }
}
