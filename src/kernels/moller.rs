//! Möller and Trumbore 1997, "Fast, minimum storage ray/triangle intersection": Cramer's rule on
//! `o + t d = v0 + u e1 + v e2`, with the determinant's only guard its being exactly zero (no
//! epsilon), branch-free over the lanes like the other tests. The edges are decided on the
//! Cramer numerators (`det*u`, `det*v`, `det*(1-u-v)`) with a bound on their rounding, as the
//! paper's test decides its own (module [`edge`]), so that no ray passes between two triangles
//! that share an edge.

use super::edge::{self, RayScale};
use super::primitive::{Context, Primitive, accept, corners_axis_aligned};
use super::{HitLanes, Lanes, RayLanes, none_left};
use crate::geometry::TriEdges;
use crate::geometry::triverts::normal_of;
use glam::Vec3;

/// Each component in all lanes. A function, not a closure or `array::map` in the kernel: those
/// are compiled on their own when not inlined, without the caller's instruction set.
#[inline(always)]
unsafe fn splat3<L: Lanes>(v: &[f32; 3]) -> [L; 3] {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { [L::splat(v[0]), L::splat(v[1]), L::splat(v[2])] }
}

/// `a x b` per lane.
#[inline(always)]
unsafe fn cross<L: Lanes>(a: &[L; 3], b: &[L; 3]) -> [L; 3] {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        [
            a[1].mul(b[2]).sub(a[2].mul(b[1])),
            a[2].mul(b[0]).sub(a[0].mul(b[2])),
            a[0].mul(b[1]).sub(a[1].mul(b[0])),
        ]
    }
}

#[inline(always)]
unsafe fn dot<L: Lanes>(a: &[L; 3], b: &[L; 3]) -> L {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { a[0].mul(b[0]).add(a[1].mul(b[1])).add(a[2].mul(b[2])) }
}

/// The largest component magnitude of `v`.
#[inline(always)]
fn max_abs(v: &[f32; 3]) -> f32 {
    v[0].abs().max(v[1].abs()).max(v[2].abs())
}

// SAFETY: `TriEdges` is `repr(C)`, `f32`s and `u32`s, its size their sum (asserted where it is
// defined).
unsafe impl Primitive for TriEdges {
    /// [`edge::ray_scale`].
    type RayPre<L: Lanes> = RayScale<L>;

    fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriEdges> {
        TriEdges::new(p, prim_id, geom_id)
    }
    fn prim_id(&self) -> u32 {
        self.prim_id
    }
    fn geom_id(&self) -> u32 {
        self.geom_id
    }
    fn normal(&self) -> [f32; 3] {
        normal_of(Vec3::from(self.e1), Vec3::from(self.e2))
    }
    fn is_axis_aligned(&self) -> bool {
        // The plane's normal is e1 x e2: an edge in the plane has that component exactly 0.
        corners_axis_aligned(&[Vec3::ZERO, Vec3::from(self.e1), Vec3::from(self.e2)])
    }
    #[inline(always)]
    unsafe fn prepare<L: Lanes>(ray: &RayLanes<L>, _: L::Mask, cx: &Context<'_>) -> RayScale<L> {
        // SAFETY: under the caller's ISA contract.
        unsafe { edge::ray_scale(ray, &cx.bounds) }
    }

    #[inline(always)]
    unsafe fn intersect<L: Lanes, const ANY: bool, const EXACT: bool>(
        &self,
        id: u32,
        ray: &RayLanes<L>,
        pre: &RayScale<L>,
        hit: &mut HitLanes<L>,
        active: L::Mask,
        cx: &Context<'_>,
    ) -> L::Mask {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            let (e1, e2, v0) = (splat3(&self.e1), splat3(&self.e2), splat3(&self.v0));
            let d = &ray.dir;
            let p = cross(d, &e2);
            let det = dot(&e1, &p);
            let o = &ray.org;
            let s = [o[0].sub(v0[0]), o[1].sub(v0[1]), o[2].sub(v0[2])];
            let q = cross(&s, &e1);
            // The original's order: one reciprocal, then u and v as products with it.
            let inv = L::splat(1.0).div(det);
            let (det_u, det_v) = (dot(&s, &p), dot(d, &q));
            let det_w = det.sub(det_u).sub(det_v);
            // The edge terms det*u, det*v, det*(1-u-v) are each within `b` of their exact values
            // (docs/math.md section 2.4); decided as the paper's test decides its own (module
            // `edge`): beyond 2b outside misses, beyond b inside hits, the rest from the corners.
            let (m1, m2) = (max_abs(&self.e1), max_abs(&self.e2));
            let b = pre
                .far
                .mul(L::splat(m1 + m2))
                .add(pre.near.mul(L::splat(m1 * m2)));
            let least = edge::least(det_u, det_v, det_w, det.sign());
            let may = L::splat(0.0).sub(b.add(b)).le(least);
            let mut m = L::mask_and(active, L::mask_and(may, det.nonzero()));
            if none_left::<L>(m) {
                return m;
            }
            let unsure = L::mask_andnot(m, b.le(least));
            m = edge::defer_or_settle::<L, EXACT>(
                m,
                unsure,
                self.prim_id,
                self.geom_id,
                ray,
                hit,
                cx,
            );
            if none_left::<L>(m) {
                return m;
            }
            let t = dot(&e2, &q).mul(inv);
            accept::<L, ANY, false>(m, t, det_u.mul(inv), det_v.mul(inv), id, ray, hit)
        }
    }
}
