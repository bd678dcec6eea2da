//! "Perfect splits": the box of the part of a triangle inside a voxel (Sutherland-Hodgman of
//! the triangle against the voxel's six planes).
//!
//! Clipping runs in f64 and the result is rounded outward to f32, so the box never loses a piece
//! of the triangle to rounding, and huge coordinates cannot overflow. A triangle lying in a voxel
//! face keeps that coordinate exactly (interpolating between equal values is exact).

use crate::geometry::Aabb;
#[cfg(doc)]
use crate::kernels::primitive::hit_box;
use crate::kernels::primitive::hit_margin;
use glam::{DVec3, Vec3};

/// Up to 3 + 6 vertices (each plane adds at most one), and one for a split plane.
const MAX_VERTS: usize = 10;

/// A convex polygon in f64: `v[..n]`.
struct Polygon {
    v: [DVec3; MAX_VERTS],
    n: usize,
}

impl Polygon {
    /// `tri` clipped to `vox` (only the planes its box crosses), or `None` when (in f64)
    /// nothing of it lies inside.
    fn clipped(tri: &[Vec3; 3], vox: &Aabb) -> Option<Polygon> {
        let tbox = Aabb::from_points(tri);
        let mut a = Polygon {
            v: [DVec3::ZERO; MAX_VERTS],
            n: 3,
        };
        for (d, s) in a.v.iter_mut().zip(tri) {
            *d = s.as_dvec3();
        }
        let mut b = Polygon {
            v: [DVec3::ZERO; MAX_VERTS],
            n: 0,
        };
        for axis in 0..3 {
            // Only the planes the triangle's box crosses can cut it.
            if tbox.min[axis] < vox.min[axis] {
                b.n = clip_plane(&a.v[..a.n], &mut b.v, axis, vox.min[axis] as f64, true);
                std::mem::swap(&mut a, &mut b);
            }
            if tbox.max[axis] > vox.max[axis] {
                b.n = clip_plane(&a.v[..a.n], &mut b.v, axis, vox.max[axis] as f64, false);
                std::mem::swap(&mut a, &mut b);
            }
            if a.n == 0 {
                return None;
            }
        }
        Some(a)
    }

    /// Its box rounded outward to f32, cut to `vox`; `None` when that is empty.
    fn boxed(&self, vox: &Aabb) -> Option<Aabb> {
        let v = &self.v[..self.n];
        let (mut lo, mut hi) = (v[0], v[0]);
        for p in &v[1..] {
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
}

/// The box of `tri` clipped to `vox`, or `None` when (in f64) nothing of it lies inside.
pub(super) fn clipped_box(tri: &[Vec3; 3], vox: &Aabb) -> Option<Aabb> {
    let tbox = Aabb::from_points(tri);
    if vox.min.cmple(tbox.min).all() && tbox.max.cmple(vox.max).all() {
        return Some(tbox);
    }
    Polygon::clipped(tri, vox)?.boxed(vox)
}

/// [`clipped_hit_box`] in each child of `vox` split by the plane `p[axis] = c` (below, above):
/// the triangle is clipped to the parent's planes once, then to each child's split plane.
pub(super) fn split_clipped_hit_boxes(
    tri: &[Vec3; 3],
    vox: &Aabb,
    axis: usize,
    c: f32,
) -> (Option<Aabb>, Option<Aabb>) {
    let m = hit_margin(&Aabb::from_points(tri));
    let Some(p) = Polygon::clipped(tri, &vox.grown(m)) else {
        return (None, None);
    };
    let child = |keep_above: bool| {
        let mut v = *vox;
        if keep_above {
            v.min[axis] = c;
        } else {
            v.max[axis] = c;
        }
        let g = v.grown(m);
        let plane = if keep_above { g.min[axis] } else { g.max[axis] };
        let mut h = Polygon {
            v: [DVec3::ZERO; MAX_VERTS],
            n: 0,
        };
        h.n = clip_plane(&p.v[..p.n], &mut h.v, axis, plane as f64, keep_above);
        if h.n == 0 {
            return None;
        }
        let b = h.boxed(&g)?.grown(m).intersection(v);
        (!b.is_empty()).then_some(b)
    };
    (child(false), child(true))
}

/// The part of `tri`'s hit box ([`hit_box`]) within `vox`, as tight as clipping makes it: the
/// box of the triangle clipped to `vox` grown by the margin, grown by the margin and cut to
/// `vox`. `None` when (in f64) no point within the margin of the triangle lies in `vox`.
pub(super) fn clipped_hit_box(tri: &[Vec3; 3], vox: &Aabb) -> Option<Aabb> {
    let tbox = Aabb::from_points(tri);
    let m = hit_margin(&tbox);
    let hb = tbox.grown(m);
    // A hit box inside the voxel is its own clip (what the clipping below gives, sooner).
    if vox.min.cmple(hb.min).all() && hb.max.cmple(vox.max).all() {
        return Some(hb);
    }
    let b = clipped_box(tri, &vox.grown(m))?.grown(m).intersection(*vox);
    (!b.is_empty()).then_some(b)
}

/// The box of the part of `tri` on one side of the plane `p[axis] = c` (`keep_above`: the side
/// `>= c`), rounded outward to f32, or `None` when (in f64) nothing of it lies there. One plane
/// instead of a voxel's six: a cheap, conservative "perfect split" for a triangle whose box
/// already bounds it in its node (the caller intersects the two boxes).
pub(super) fn half_box(tri: &[Vec3; 3], axis: usize, c: f32, keep_above: bool) -> Option<Aabb> {
    let mut src = [DVec3::ZERO; 3];
    for (d, s) in src.iter_mut().zip(tri) {
        *d = s.as_dvec3();
    }
    let mut dst = [DVec3::ZERO; MAX_VERTS];
    let n = clip_plane(&src, &mut dst, axis, c as f64, keep_above);
    if n == 0 {
        return None;
    }
    let (mut lo, mut hi) = (dst[0], dst[0]);
    for p in &dst[1..n] {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    Some(Aabb {
        min: Vec3::new(down(lo.x), down(lo.y), down(lo.z)),
        max: Vec3::new(up(hi.x), up(hi.y), up(hi.z)),
    })
}

/// The boxes of the parts of `tri` below (`<= c`) and above (`>= c`) the plane `p[axis] = c`,
/// each `None` when nothing of the triangle lies on that side: [`half_box`] for both sides in
/// one pass. In f32, each crossing point widened on the other axes by 16 ulps of the
/// triangle's largest coordinate there (more than the rounding of `p + (q - p) t`), so the
/// boxes still hold the parts; a crossing that is not finite (huge coordinates) takes the f64
/// path instead.
pub(super) fn split_boxes(tri: &[Vec3; 3], axis: usize, c: f32) -> (Option<Aabb>, Option<Aabb>) {
    let at = |v: &Vec3| AsRef::<[f32; 3]>::as_ref(v)[axis];
    let d = [at(&tri[0]) - c, at(&tri[1]) - c, at(&tri[2]) - c];
    let (mut below, mut above) = (Aabb::EMPTY, Aabb::EMPTY);
    let (mut cross_lo, mut cross_hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    let mut crossings = 0;
    for i in 0..3 {
        let j = (i + 1) % 3;
        // The sign of a rounded difference is exact: these say which side each vertex is on.
        if d[i] <= 0.0 {
            below = below.grow(tri[i]);
        }
        if d[i] >= 0.0 {
            above = above.grow(tri[i]);
        }
        if (d[i] < 0.0 && d[j] > 0.0) || (d[i] > 0.0 && d[j] < 0.0) {
            let t = d[i] / (d[i] - d[j]);
            let x = tri[i] + (tri[j] - tri[i]) * t;
            if !x.is_finite() {
                return (half_box(tri, axis, c, false), half_box(tri, axis, c, true));
            }
            cross_lo = cross_lo.min(x);
            cross_hi = cross_hi.max(x);
            crossings += 1;
        }
    }
    if crossings > 0 {
        let m = tri[0].abs().max(tri[1].abs()).max(tri[2].abs());
        let mut e = m * (16.0 * f32::EPSILON) + Vec3::splat(f32::MIN_POSITIVE);
        e[axis] = 0.0;
        let mut x = Aabb {
            min: cross_lo - e,
            max: cross_hi + e,
        };
        // On the split axis a crossing is the plane itself.
        x.min[axis] = c;
        x.max[axis] = c;
        below = below.union(x);
        above = above.union(x);
    }
    let some = |b: Aabb| (!b.is_empty()).then_some(b);
    (some(below), some(above))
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
    fn a_split_clips_each_child_as_the_child_alone_is_clipped() {
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32 * 4.0 - 2.0
        };
        let mut straddled = 0;
        for i in 0..20_000 {
            let tri = [0; 3].map(|_| Vec3::new(rnd(), rnd(), rnd()));
            let (a, b) = (
                Vec3::new(rnd(), rnd(), rnd()),
                Vec3::new(rnd(), rnd(), rnd()),
            );
            let vox = Aabb {
                min: a.min(b),
                max: a.max(b),
            };
            let axis = i % 3;
            let t = (rnd() + 2.0) / 4.0;
            let c = vox.min[axis] + t * (vox.max[axis] - vox.min[axis]);
            let (mut vl, mut vr) = (vox, vox);
            vl.max[axis] = c;
            vr.min[axis] = c;
            let (l, r) = split_clipped_hit_boxes(&tri, &vox, axis, c);
            // The same planes in another order: the same boxes, to the bit.
            assert_eq!(l, clipped_hit_box(&tri, &vl), "{tri:?} {vox:?} {axis} {c}");
            assert_eq!(r, clipped_hit_box(&tri, &vr), "{tri:?} {vox:?} {axis} {c}");
            straddled += (l.is_some() && r.is_some()) as usize;
        }
        assert!(straddled > 2_000, "{straddled}");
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

    #[test]
    fn half_box_keeps_the_side_of_one_plane() {
        let tri = [
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 1.0),
        ];
        let below = half_box(&tri, 0, 1.0, false).unwrap();
        assert_eq!(below.min, Vec3::ZERO);
        assert_eq!(below.max, Vec3::new(1.0, 2.0, 1.0));
        let above = half_box(&tri, 0, 1.0, true).unwrap();
        assert_eq!(above.min, Vec3::new(1.0, 0.0, 0.0));
        assert!(above.max.x == 2.0 && above.max.y >= 1.0 && above.max.z >= 0.5);
        assert_eq!(half_box(&tri, 1, 3.0, true), None);
        // Rounded outward: it holds what clipping to the whole half-space keeps.
        let thin = [
            Vec3::new(0.1, 0.2, 0.3),
            Vec3::new(0.7, 0.9, 0.35),
            Vec3::new(0.71, 0.91, 0.3),
        ];
        let half = half_box(&thin, 1, 0.5, true).unwrap();
        let vox = Aabb {
            min: Vec3::new(-1.0, 0.5, -1.0),
            max: Vec3::splat(1.0),
        };
        let full = clipped_box(&thin, &vox).unwrap();
        assert!(half.min.cmple(full.min).all() && full.max.cmple(half.max).all());
    }

    #[test]
    fn split_boxes_hold_both_parts() {
        let mut s = 7u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1 << 24) as f32 - 0.5
        };
        for k in 0..2000 {
            let scale = [1.0f32, 1e-20, 1e20, 3e37][k % 4];
            let tri = [0; 3].map(|_| Vec3::new(rnd(), rnd(), rnd()) * scale);
            let axis = k % 3;
            let c = rnd() * 0.5 * scale;
            let (b, a) = split_boxes(&tri, axis, c);
            for (got, above) in [(b, false), (a, true)] {
                match (got, half_box(&tri, axis, c, above)) {
                    (Some(g), Some(h)) => {
                        assert!(
                            g.min.cmple(h.min).all() && h.max.cmple(g.max).all(),
                            "{tri:?}"
                        )
                    }
                    (None, None) => {}
                    // Only a vertex exactly in the plane can make the two disagree.
                    (g, h) => assert!(tri.iter().any(|v| v[axis] == c), "{g:?} {h:?}"),
                }
            }
        }
    }
}
