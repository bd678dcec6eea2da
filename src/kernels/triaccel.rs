//! The paper's hit test (section 2 of `docs/math.md`): Plücker/barycentric hybrid, aperture test
//! before distance test, branch-free over the lanes of a packet. Written once for every width.
//! Its edge terms carry a bound on their rounding; the rare lanes within it of an edge are
//! decided from the triangle's corners (module [`edge`]), so that no ray passes between two
//! triangles that share an edge.

use super::edge::{self, RayScale};
use super::primitive::{Context, Primitive, accept, corners_axis_aligned};
use super::{Lanes, none_left};
use crate::geometry::TriAccel;
use crate::geometry::triaccel::UV_OF_W;
use glam::Vec3;

// The types of `intersect`'s signature, public beside it as well: code that calls this kernel
// imports them from the module it calls.
pub use super::primitive::{HitLanes, NO_HIT, RayLanes};

/// Tests triangle `tri` (index `id`) against the `active` lanes and records closer hits in `hit`.
/// Returns the lanes that hit it within `[tnear, hit.t]`. `scale` is the rays'
/// [`edge::ray_scale`].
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
#[allow(clippy::too_many_arguments)]
pub unsafe fn intersect<L: Lanes, const ANY: bool, const EXACT: bool>(
    tri: &TriAccel,
    id: u32,
    ray: &RayLanes<L>,
    scale: &RayScale<L>,
    hit: &mut HitLanes<L>,
    active: L::Mask,
    cx: &Context<'_>,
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
        let (det, dett) = if cx.axis_aligned_path && tri.is_axis_aligned() {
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
        let det_w = det.sub(detu).sub(detv);
        // Each of det*u, det*v and det*(1-u-v) is within `b` of its exact value (module
        // `edge`). The paper's aperture test on the sign bits, as the least of the three terms
        // times det's sign: the lanes where it is above -2b may hit (2b: where det's own sign
        // is wrong, the terms are within b of zero). det = 0 (a ray in the triangle's plane)
        // is excluded explicitly.
        let b = scale.far.mul(L::splat(tri.edge_scale())).add(scale.near);
        let least = edge::least(detu, detv, det_w, det.sign());
        let may = L::splat(0.0).sub(b.add(scale.near)).le(least);
        let mut m = L::mask_and(L::mask_and(may, det.nonzero()), active);
        if none_left::<L>(m) {
            return m;
        }
        // Those whose terms are all beyond b on det's side hit; the others are decided from
        // the corners, as the other triangle of their edge decides them.
        let unsure = L::mask_andnot(m, b.le(least));
        m = edge::defer_or_settle::<L, EXACT>(m, unsure, tri.prim_id, tri.geom_id, ray, hit, cx);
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
    /// [`edge::ray_scale`].
    type RayPre<L: Lanes> = RayScale<L>;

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
        // SAFETY: forwarded under the caller's ISA contract.
        unsafe { intersect::<L, ANY, EXACT>(self, id, ray, pre, hit, active, cx) }
    }
}
