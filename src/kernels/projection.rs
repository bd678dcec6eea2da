//! Wald's 2004 projection test on its own TriAccel ([`ProjAccel`]): the distance to the plane
//! first (the one division), then the hit point projected onto the plane perpendicular to the
//! dominant axis and its barycentrics from two precomputed edge equations. The paper's test
//! reorders this, aperture before distance, so that rays missing the triangle skip the division.
//! The barycentrics are decided with a bound on their rounding, as the paper's test decides its
//! edge terms (module [`edge`]), so that no ray passes between two triangles that share an edge.

use super::edge::{self, RayScale};
use super::primitive::{Context, Primitive, accept};
use super::{HitLanes, Lanes, RayLanes, none_left};
use crate::geometry::ProjAccel;
use crate::geometry::projaccel::UV_OF_K;
use glam::Vec3;

// SAFETY: `ProjAccel` is `repr(C)`, `f32`s and `u32`s, its size their sum (asserted where it is
// defined).
unsafe impl Primitive for ProjAccel {
    /// [`edge::ray_scale`].
    type RayPre<L: Lanes> = RayScale<L>;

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
            // Each barycentric times |nd| is within `b` of its exact value (docs/math.md section
            // 2.4: the bound grows with t's rounding, which dividing by a small nd magnifies, so
            // it is kept in units of |nd|); decided as the paper's test decides its edge terms
            // (module `edge`): beyond 2b outside misses, beyond b inside hits, the rest from the
            // corners.
            let nda = nd.abs();
            let (bw, gw) = (beta.mul(nda), gamma.mul(nda));
            let ww = nda.sub(bw).sub(gw);
            let kb =
                L::splat(self.b_nu.abs() + self.b_nv.abs() + self.c_nu.abs() + self.c_nv.abs());
            // D |t|, with D = near / EDGE_BOUND.
            let reach = t.abs().mul(pre.near.mul(L::splat(1.0 / edge::EDGE_BOUND)));
            let b = pre
                .near
                .mul(reach.mul(kb).add(L::splat(1.0)))
                .add(pre.far.mul(kb));
            // The least of the three (NaN where any is: `ww` is then NaN, and `min` keeps it).
            let least = bw.min(gw).min(ww);
            let may = L::splat(0.0).sub(b.add(b)).le(least);
            let mut m = L::mask_and(m, may);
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
            accept::<L, ANY, false>(m, t, beta, gamma, id, ray, hit)
        }
    }
}
