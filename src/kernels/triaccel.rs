//! The paper's hit test (section 2 of `docs/math.md`): Plücker/barycentric hybrid, aperture test
//! before distance test, branch-free over the lanes of a packet. Written once for every width.

use super::primitive::{EDGE_TOLERANCE, Primitive, accept, corners_axis_aligned};
use super::{Lanes, none_left};
use crate::geometry::TriAccel;
use crate::geometry::triaccel::UV_OF_W;
use glam::Vec3;

// The types of `intersect`'s signature, public beside it as well: code that calls this kernel
// imports them from the module it calls.
pub use super::primitive::{HitLanes, NO_HIT, RayLanes};

/// Tests triangle `tri` (index `id`) against the `active` lanes and records closer hits in `hit`.
/// Returns the lanes that hit it within `[tnear, hit.t]`.
///
/// Ties are broken toward the lower record index (the build's order), so the reported triangle
/// does not depend on the order in which a traversal happens to visit the triangles (single ray
/// vs packet).
///
/// With `ANY` (occlusion) only the returned lanes matter: a lane leaves the packet at its first
/// hit, so nothing is recorded in `hit`, and the index tie-break is moot (any hit at
/// `t <= hit.t` blocks, as the full test accepts it against the initial [`NO_HIT`]).
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn intersect<L: Lanes, const ANY: bool>(
    tri: &TriAccel,
    id: u32,
    ray: &RayLanes<L>,
    hit: &mut HitLanes<L>,
    active: L::Mask,
    axis_aligned_path: bool,
) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let w = tri.w();
        let (u, v) = UV_OF_W[w];
        let (o, d) = (&ray.org, &ray.dir);
        // The origin seen from the vertex: exact or nearly so at any distance from the origin.
        let pu = L::splat(tri.pu).sub(o[u]);
        let pv = L::splat(tri.pv).sub(o[v]);
        let pw = L::splat(tri.pw).sub(o[w]);
        let (det, dett) = if axis_aligned_path && tri.is_axis_aligned() {
            // nu = nv = 0: four multiplies fewer.
            (d[w], pw)
        } else {
            let nu = L::splat(tri.nu);
            let nv = L::splat(tri.nv);
            let det = d[u].mul(nu).add(d[v].mul(nv)).add(d[w]);
            let dett = pw.add(pu.mul(nu)).add(pv.mul(nv));
            (det, dett)
        };
        // det * (hit - p) in the (u, v) plane, without dividing by det.
        let du = d[u].mul(dett).sub(pu.mul(det));
        let dv = d[v].mul(dett).sub(pv.mul(det));
        let detu = L::splat(tri.e1v).mul(du).sub(L::splat(tri.e1u).mul(dv));
        let detv = L::splat(tri.e0u).mul(dv).sub(L::splat(tri.e0v).mul(du));
        // Aperture test, the paper's sign-bit test with an edge tolerance: det*u, det*v and
        // det*(1-u-v), each moved EDGE_TOLERANCE*det toward det's side, share det's sign. A
        // ray exactly on an edge then passes (its term is zero, moved to det's side). det = 0 (a
        // ray in the triangle's plane) would pass on signed zeros alone, so it is excluded
        // explicitly.
        // (The third term is taken from det + e, computed while detu and detv are: the same
        // latency as the paper's det - detu - detv.)
        let e = det.mul(L::splat(EDGE_TOLERANCE));
        let det_w = det.add(e).sub(detu).sub(detv);
        let inside = L::mask_and(
            L::signs_agree(detu.add(e), detv.add(e), det_w, det),
            det.nonzero(),
        );
        let m = L::mask_and(inside, active);
        if none_left::<L>(m) {
            return m;
        }
        // Distance test for the rays through the aperture: the one division.
        let rdet = L::splat(1.0).div(det);
        let t = dett.mul(rdet);
        accept::<L, ANY, false>(m, t, detu.mul(rdet), detv.mul(rdet), id, ray, hit)
    }
}

impl Primitive for TriAccel {
    type RayPre<L: Lanes> = ();

    fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriAccel> {
        let rec = TriAccel::new(p, prim_id, geom_id)?;
        // The flag is the kernel's test of nu = nv = 0; it should agree with the geometry.
        debug_assert!(!rec.is_axis_aligned() || corners_axis_aligned(&p));
        Some(rec)
    }
    fn prim_id(&self) -> u32 {
        self.prim_id
    }
    fn geom_id(&self) -> u32 {
        self.geom_id
    }
    fn normal(&self) -> [f32; 3] {
        TriAccel::normal(self)
    }
    fn is_axis_aligned(&self) -> bool {
        TriAccel::is_axis_aligned(self)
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
        axis_aligned_path: bool,
    ) -> L::Mask {
        // SAFETY: forwarded under the caller's ISA contract.
        unsafe { intersect::<L, ANY>(self, id, ray, hit, active, axis_aligned_path) }
    }
}
