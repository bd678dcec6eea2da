//! Wald's 2004 projection test on its own TriAccel ([`ProjAccel`]): the distance to the plane
//! first (the one division), then the hit point projected onto the plane perpendicular to the
//! dominant axis and its barycentrics from two precomputed edge equations. The paper's test
//! reorders this, aperture before distance, so that rays missing the triangle skip the division.

use super::primitive::{EDGE_TOLERANCE, Primitive, accept};
use super::{HitLanes, Lanes, RayLanes, none_left};
use crate::geometry::ProjAccel;
use crate::geometry::projaccel::UV_OF_K;
use glam::Vec3;

impl Primitive for ProjAccel {
    type RayPre<L: Lanes> = ();

    fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<ProjAccel> {
        ProjAccel::new(p, prim_id, geom_id)
    }
    fn prim_id(&self) -> u32 {
        self.prim_id
    }
    fn geom_id(&self) -> u32 {
        self.geom_id
    }
    fn normal(&self) -> [f32; 3] {
        ProjAccel::normal(self)
    }
    fn is_axis_aligned(&self) -> bool {
        self.n_u == 0.0 && self.n_v == 0.0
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
            let k = self.axis();
            let (u, v) = UV_OF_K[k];
            let (o, d) = (&ray.org, &ray.dir);
            let (n_u, n_v) = (L::splat(self.n_u), L::splat(self.n_v));
            // The vertex seen from the origin: exact or nearly so at any distance from the origin.
            let ak = L::splat(self.a_k).sub(o[k]);
            let au = L::splat(self.a_u).sub(o[u]);
            let av = L::splat(self.a_v).sub(o[v]);
            let nd = d[k].add(n_u.mul(d[u])).add(n_v.mul(d[v]));
            let t = ak.add(n_u.mul(au)).add(n_v.mul(av)).div(nd);
            // Distance test first (Wald's early exit); a ray parallel to the plane (nd = 0)
            // has no distance.
            let m = L::mask_and(
                L::mask_and(active, nd.nonzero()),
                L::mask_and(ray.tnear.le(t), t.le(hit.t)),
            );
            if none_left::<L>(m) {
                return m;
            }
            // The hit point relative to the vertex.
            let hu = t.mul(d[u]).sub(au);
            let hv = t.mul(d[v]).sub(av);
            let beta = L::splat(self.b_nu).mul(hu).add(L::splat(self.b_nv).mul(hv));
            let gamma = L::splat(self.c_nu).mul(hu).add(L::splat(self.c_nv).mul(hv));
            // The edge tolerance, for the cracks every test without a shear has.
            let lo = L::splat(-EDGE_TOLERANCE);
            let inside = L::mask_and(
                L::mask_and(lo.le(beta), lo.le(gamma)),
                beta.add(gamma).le(L::splat(1.0 + EDGE_TOLERANCE)),
            );
            accept::<L, ANY, false>(L::mask_and(m, inside), t, beta, gamma, id, ray, hit)
        }
    }
}
