//! Möller and Trumbore 1997, "Fast, minimum storage ray/triangle intersection": Cramer's rule on
//! `o + t d = v0 + u e1 + v e2`, with the determinant's only guard its being exactly zero (no
//! epsilon), branch-free over the lanes like the other tests.

use super::primitive::{EDGE_TOLERANCE, Primitive, accept, corners_axis_aligned};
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

impl Primitive for TriEdges {
    type RayPre<L: Lanes> = ();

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
    unsafe fn prepare<L: Lanes>(_: &RayLanes<L>, _: L::Mask) {}

    #[inline(always)]
    unsafe fn intersect<L: Lanes, const ANY: bool>(
        &self,
        id: u32,
        ray: &RayLanes<L>,
        _: &(),
        hit: &mut HitLanes<L>,
        active: L::Mask,
        _axis_aligned_path: bool,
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
            let u = dot(&s, &p).mul(inv);
            let v = dot(d, &q).mul(inv);
            // The edge tolerance, for the cracks every test without a shear has.
            let lo = L::splat(-EDGE_TOLERANCE);
            let inside = L::mask_and(
                L::mask_and(lo.le(u), lo.le(v)),
                lo.le(L::splat(1.0).sub(u).sub(v)),
            );
            // det = 0 gives u = v = NaN or ±inf, which the compares above already refuse; the
            // explicit test keeps that independent of the sign of an infinite u.
            let m = L::mask_and(active, L::mask_and(inside, det.nonzero()));
            if none_left::<L>(m) {
                return m;
            }
            let t = dot(&e2, &q).mul(inv);
            accept::<L, ANY, false>(m, t, u, v, id, ray, hit)
        }
    }
}
