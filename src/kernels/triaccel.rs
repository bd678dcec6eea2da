//! The paper's hit test (section 2 of `docs/math.md`): Plücker/barycentric hybrid, aperture test
//! before distance test, branch-free over the lanes of a packet. Written once for every width,
//! and for both ways of filling the lanes: one triangle against a packet's rays (each record
//! field broadcast), or one ray against a leaf's triangles (a record per lane, the ray
//! broadcast), with the same arithmetic per ray and triangle, so both report the same bits.
//! Its edge terms carry a bound on their rounding; the rare lanes within it of an edge are
//! decided from the triangle's corners (module [`edge`]), so that no ray passes between two
//! triangles that share an edge.

use super::Blocks;
use super::edge::{self, RayScale};
use super::primitive::{Context, Primitive, accept_ids, corners_axis_aligned, fold_lanes};
use super::{Lanes, none_left};
use crate::geometry::TriAccel;
use crate::geometry::triaccel::{CI_EDGE_SCALE, CI_W_MASK, UV_OF_W};
use glam::Vec3;

// The types of `intersect`'s signature, public beside it as well: code that calls this kernel
// imports them from the module it calls.
pub use super::primitive::{HitLanes, NO_HIT, RayLanes};

/// The record fields the test reads, as lanes, and each lane's record index.
#[derive(Clone, Copy)]
pub struct Fields<L: Lanes> {
    pub nu: L,
    pub nv: L,
    pub pw: L,
    pub pu: L,
    pub pv: L,
    pub e0u: L,
    pub e0v: L,
    pub e1u: L,
    pub e1v: L,
    pub edge_scale: L,
    pub ids: L::Ids,
}

impl<L: Lanes> Fields<L> {
    /// Record `tri` (index `id`) in every lane.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    #[inline(always)]
    pub unsafe fn splat(tri: &TriAccel, id: u32) -> Fields<L> {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            Fields {
                nu: L::splat(tri.nu),
                nv: L::splat(tri.nv),
                pw: L::splat(tri.pw),
                pu: L::splat(tri.pu),
                pv: L::splat(tri.pv),
                e0u: L::splat(tri.e0u),
                e0v: L::splat(tri.e0v),
                e1u: L::splat(tri.e1u),
                e1v: L::splat(tri.e1v),
                edge_scale: L::splat(tri.edge_scale()),
                ids: L::ids_splat(id),
            }
        }
    }

    /// Records `first..first + L::WIDTH` of `tris` in lanes `0..` (a run that starts a block, or
    /// lies in one at a multiple of `L::WIDTH`: [`Blocks::lanes`]), each field one load. The
    /// lanes past the records a leaf holds read the block's filler ([`Primitive::filler`]), which
    /// the test never reports, so no hit ever names them.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]), and `first` as
    /// [`Blocks::lanes`] asks.
    #[inline(always)]
    pub unsafe fn load(tris: &Blocks<TriAccel>, first: usize) -> Fields<L> {
        // SAFETY: lane operations under the caller's ISA contract, which also gives the run
        // that the loads need; a load of `L::WIDTH <= 16` of 16 values.
        unsafe {
            let field = |j: usize| tris.lanes::<L>(first, j);
            let mut ids = [0u32; 16];
            for (k, id) in ids.iter_mut().enumerate().take(L::WIDTH) {
                *id = (first + k) as u32;
            }
            Fields {
                nu: field(word::NU),
                nv: field(word::NV),
                pw: field(word::PW),
                pu: field(word::PU),
                pv: field(word::PV),
                e0u: field(word::E0U),
                e0v: field(word::E0V),
                e1u: field(word::E1U),
                e1v: field(word::E1V),
                edge_scale: field(word::CI).and(L::splat(f32::from_bits(CI_EDGE_SCALE))),
                ids: L::ids_load(ids.as_ptr()),
            }
        }
    }
}

/// Where each field the test reads lies in a record, in words.
mod word {
    use crate::geometry::TriAccel;
    use std::mem::offset_of;
    pub const NU: usize = offset_of!(TriAccel, nu) / 4;
    pub const NV: usize = offset_of!(TriAccel, nv) / 4;
    pub const PW: usize = offset_of!(TriAccel, pw) / 4;
    pub const PU: usize = offset_of!(TriAccel, pu) / 4;
    pub const PV: usize = offset_of!(TriAccel, pv) / 4;
    pub const E0U: usize = offset_of!(TriAccel, e0u) / 4;
    pub const E0V: usize = offset_of!(TriAccel, e0v) / 4;
    pub const E1U: usize = offset_of!(TriAccel, e1u) / 4;
    pub const E1V: usize = offset_of!(TriAccel, e1v) / 4;
    pub const CI: usize = offset_of!(TriAccel, ci) / 4;
}

/// Where the lanes' triangles lie: each lane's projection axes `(u, v, w)` (the record's `w`),
/// and which triangle each lane holds (for the decision near an edge).
pub trait Projection<L: Lanes> {
    /// Every lane's triangle is axis-aligned and the scene takes the cheaper path for those
    /// (four multiplies fewer, the same bits).
    fn axis_aligned(&self) -> bool;

    /// Vector `x`'s components on each lane's `u`, `v` and `w` axes.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    unsafe fn uvw(&self, x: &[L; 3]) -> [L; 3];

    /// Lane `k`'s triangle: its mesh and its index there (`[geom_id, prim_id]`), for the
    /// decision near an edge ([`edge::settle_by`]).
    fn triangle(&self, k: usize) -> [u32; 2];
}

/// One triangle in every lane (a packet's test).
pub struct OneTriangle {
    w: usize,
    axis_aligned: bool,
    prim_id: u32,
    geom_id: u32,
}

impl OneTriangle {
    #[inline(always)]
    pub fn new(tri: &TriAccel, cx: &Context<'_>) -> OneTriangle {
        OneTriangle {
            w: tri.w(),
            axis_aligned: cx.axis_aligned_path && tri.is_axis_aligned(),
            prim_id: tri.prim_id,
            geom_id: tri.geom_id,
        }
    }
}

impl<L: Lanes> Projection<L> for OneTriangle {
    #[inline(always)]
    fn axis_aligned(&self) -> bool {
        self.axis_aligned
    }
    #[inline(always)]
    unsafe fn uvw(&self, x: &[L; 3]) -> [L; 3] {
        let (u, v) = UV_OF_W[self.w];
        [x[u], x[v], x[self.w]]
    }
    #[inline(always)]
    fn triangle(&self, _: usize) -> [u32; 2] {
        [self.geom_id, self.prim_id]
    }
}

/// A triangle per lane (one ray against several records): the axes picked per lane by
/// selects. Axis-aligned triangles take the general form, which gives them the same bits
/// (their `nu = nv = 0` terms add zeros).
pub struct LaneTriangles<'a, L: Lanes> {
    /// Lanes whose `w` is 0, 1 and 2.
    w_is: [L::Mask; 3],
    tris: &'a Blocks<TriAccel>,
    first: usize,
}

impl<'a, L: Lanes> LaneTriangles<'a, L> {
    /// Records `first..` of `tris` as [`Fields::load`] puts them in lanes.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]), and `first` as [`Fields::load`]
    /// asks.
    #[inline(always)]
    pub unsafe fn new(tris: &'a Blocks<TriAccel>, first: usize) -> LaneTriangles<'a, L> {
        // SAFETY: lane operations under the caller's ISA contract, which gives the run the
        // load reads.
        unsafe {
            // `w` in the low bits of a float 1.0 (`w` ulps above it): a normal float, so that
            // the compare is exact under FTZ/DAZ too (the bits of `w` alone are subnormals, which
            // DAZ reads as zero).
            let one = 1.0f32.to_bits();
            let ci = tris.lanes::<L>(first, word::CI);
            let w = ci
                .and(L::splat(f32::from_bits(CI_W_MASK)))
                .xor(L::splat(f32::from_bits(one)));
            LaneTriangles {
                w_is: [0, 1, 2].map(|a| w.eq(L::splat(f32::from_bits(one + a)))),
                tris,
                first,
            }
        }
    }
}

impl<L: Lanes> Projection<L> for LaneTriangles<'_, L> {
    #[inline(always)]
    fn axis_aligned(&self) -> bool {
        false
    }
    #[inline(always)]
    unsafe fn uvw(&self, x: &[L; 3]) -> [L; 3] {
        let [w0, w1, w2] = self.w_is;
        // UV_OF_W per lane: u is 1 where w = 0, else 0; v is 1 where w = 2, else 2.
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            [
                L::select(w0, x[1], x[0]),
                L::select(w2, x[1], x[2]),
                L::select(w0, x[0], L::select(w1, x[1], x[2])),
            ]
        }
    }
    #[inline(always)]
    fn triangle(&self, k: usize) -> [u32; 2] {
        let t = self.tris.get(self.first + k);
        [t.geom_id, t.prim_id]
    }
}

/// Tests the triangles of `tri` (placed by `axes`) against the `active` lanes and records closer
/// hits in `hit`. Returns the lanes that hit their triangle within `[tnear, hit.t]`. `scale` is
/// the rays' [`edge::ray_scale`].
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
pub unsafe fn intersect<L: Lanes, A: Projection<L>, const ANY: bool, const EXACT: bool>(
    tri: &Fields<L>,
    axes: &A,
    ray: &RayLanes<L>,
    scale: &RayScale<L>,
    hit: &mut HitLanes<L>,
    active: L::Mask,
    cx: &Context<'_>,
) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let [ou, ov, ow] = axes.uvw(&ray.org);
        let [du_, dv_, dw_] = axes.uvw(&ray.dir);
        // The origin seen from the vertex: exact or nearly so at any distance from the origin.
        let pu = tri.pu.sub(ou);
        let pv = tri.pv.sub(ov);
        let pw = tri.pw.sub(ow);
        let (det, dett) = if axes.axis_aligned() {
            // nu = nv = 0: four multiplies fewer.
            (dw_, pw)
        } else {
            let det = du_.mul(tri.nu).add(dv_.mul(tri.nv)).add(dw_);
            let dett = pw.add(pu.mul(tri.nu)).add(pv.mul(tri.nv));
            (det, dett)
        };
        // det * (hit - p) in the (u, v) plane, without dividing by det.
        let du = du_.mul(dett).sub(pu.mul(det));
        let dv = dv_.mul(dett).sub(pv.mul(det));
        let detu = tri.e1v.mul(du).sub(tri.e1u.mul(dv));
        let detv = tri.e0u.mul(dv).sub(tri.e0v.mul(du));
        let det_w = det.sub(detu).sub(detv);
        // Each of det*u, det*v and det*(1-u-v) is within `b` of its exact value (module
        // `edge`). The paper's aperture test on the sign bits, as the least of the three terms
        // times det's sign: the lanes where it is above -2b may hit (2b: where det's own sign
        // is wrong, the terms are within b of zero). det = 0 (a ray in the triangle's plane)
        // is excluded explicitly.
        let b = scale.far.mul(tri.edge_scale).add(scale.near);
        let least = edge::least(detu, detv, det_w, det.sign());
        let may = L::splat(0.0).sub(b.add(scale.near)).le(least);
        let mut m = L::mask_and(L::mask_and(may, det.nonzero()), active);
        if none_left::<L>(m) {
            return m;
        }
        // Those whose terms are all beyond b on det's side hit; the others are decided from
        // the corners, as the other triangle of their edge decides them.
        let unsure = L::mask_andnot(m, b.le(least));
        m = if EXACT {
            if L::any(unsure) {
                edge::settle_by::<L>(m, unsure, |k| axes.triangle(k), ray, cx)
            } else {
                m
            }
        } else {
            edge::defer::<L>(m, unsure, hit)
        };
        if none_left::<L>(m) {
            return m;
        }
        // Distance test for the rays through the aperture: the one division.
        let rdet = L::splat(1.0).div(det);
        let t = dett.mul(rdet);
        accept_ids::<L, ANY, false>(m, t, detu.mul(rdet), detv.mul(rdet), tri.ids, ray, hit)
    }
}

// SAFETY: `TriAccel` is `repr(C)`, `f32`s and `u32`s, its size their sum (asserted where it is
// defined).
unsafe impl Primitive for TriAccel {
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
    #[inline(always)]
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
        unsafe {
            let axes = OneTriangle::new(self, cx);
            intersect::<L, _, ANY, EXACT>(
                &Fields::splat(self, id),
                &axes,
                ray,
                pre,
                hit,
                active,
                cx,
            )
        }
    }

    /// NaN plane coefficients: the determinant and every term of the test are NaN in its lane,
    /// which no compare of the test passes.
    fn filler(self) -> TriAccel {
        TriAccel {
            nu: f32::NAN,
            nv: f32::NAN,
            ..self
        }
    }

    const LEAF_BLOCK: usize = 4;

    #[inline(always)]
    unsafe fn intersect_lanes<B: Lanes, const ANY: bool, const EXACT: bool>(
        tris: &Blocks<TriAccel>,
        first: usize,
        count: usize,
        ray: &RayLanes<f32>,
        pre: &RayScale<f32>,
        hit: &mut HitLanes<f32>,
        cx: &Context<'_>,
    ) -> bool {
        debug_assert!((1..=B::WIDTH).contains(&count));
        // SAFETY: lane operations under the caller's ISA contract, which also gives the run of
        // one to `B::WIDTH` records that the loads need.
        unsafe {
            let [ox, oy, oz] = ray.org;
            let [dx, dy, dz] = ray.dir;
            let rays = RayLanes {
                org: [B::splat(ox), B::splat(oy), B::splat(oz)],
                dir: [B::splat(dx), B::splat(dy), B::splat(dz)],
                tnear: B::splat(ray.tnear),
            };
            let scale = RayScale {
                near: B::splat(pre.near),
                far: B::splat(pre.far),
            };
            // Every lane starts from the ray's running hit; the closest of them is its new one.
            let mut lanes = HitLanes {
                t: B::splat(hit.t),
                u: B::splat(hit.u),
                v: B::splat(hit.v),
                id: B::ids_splat(hit.id),
                pending: B::mask_from_bits(0),
            };
            // The whole block: its lanes after `count` hold filler, which never hits.
            let active = B::mask_from_bits((1 << B::WIDTH) - 1);
            let axes = LaneTriangles::<B>::new(tris, first);
            let fields = Fields::load(tris, first);
            let m = intersect::<B, _, false, EXACT>(
                &fields, &axes, &rays, &scale, &mut lanes, active, cx,
            );
            fold_lanes::<B, ANY>(m, &lanes, hit)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Aabb;

    /// A small xorshift generator: the tests need no crate for it.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// Triangles of a jittered grid (shared edges and corners, some in a plane z = const), a
    /// sliver, coincident and stacked pairs, and rays at their corners, edges and insides from near and far.
    fn cases(rng: &mut Rng, flat: bool) -> (Vec<TriAccel>, Vec<RayLanes<f32>>, Aabb) {
        let n = 4;
        let z = |rng: &mut Rng| if flat { 0.5 } else { rng.next() * 0.3 };
        let mut v = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                v.push(Vec3::new(
                    i as f32 + rng.next() * 0.4,
                    j as f32 + rng.next() * 0.4,
                    z(rng),
                ));
            }
        }
        let at = |i: usize, j: usize| v[j * (n + 1) + i];
        let mut corners = Vec::new();
        for j in 0..n {
            for i in 0..n {
                corners.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                corners.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        corners.push([at(0, 0), at(n, n), at(n, n) + Vec3::new(1e-4, 0.0, 0.0)]);
        // Coincident triangles in consecutive records (hits that tie exactly, away from edges),
        // and copies a little below (the first record in order hit farther than the next).
        for k in (0..corners.len()).step_by(5).rev() {
            let below = Vec3::new(0.0, 0.0, if k % 2 == 0 { 0.0 } else { -0.05 });
            corners.insert(k, corners[k].map(|p| p + below));
        }
        let tris: Vec<TriAccel> = corners
            .iter()
            .enumerate()
            .filter_map(|(k, p)| TriAccel::new(*p, k as u32, 0))
            .collect();
        let bounds = corners
            .iter()
            .flatten()
            .fold(Aabb::EMPTY, |b, p| b.union(Aabb::from_points(&[*p])));
        let mut rays = Vec::new();
        for p in &corners {
            for target in [p[0], (p[0] + p[1]) * 0.5, (p[0] + p[1] + p[2]) / 3.0] {
                for dist in [1.0, 1e3] {
                    let org = target
                        + Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() + 0.1) * dist;
                    rays.push(RayLanes {
                        org: org.into(),
                        dir: (target - org).into(),
                        tnear: 0.0,
                    });
                }
            }
        }
        (tris, rays, bounds)
    }

    /// One ray against one to four consecutive records in the lanes of a block reports what
    /// testing them one after another with the scalar kernel does, bit for bit: the hit, its
    /// record, the records left near an edge, and (for occlusion) the first hit in order. The
    /// block's lanes after its records hold filler made from its first record (`Blocks::push`);
    /// that filler never being reported is `filler_is_never_hit`'s to show (here a copy of the
    /// first record would lose every tie to it).
    #[test]
    fn a_block_of_records_tests_as_the_records_one_by_one() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let mut seen = [0usize; 3];
        for flat in [false, true] {
            let (tris, rays, bounds) = cases(&mut rng, flat);
            for axis_aligned_path in [false, true] {
                let cx = Context {
                    meshes: &[],
                    bounds,
                    axis_aligned_path,
                };
                for ray in &rays {
                    // SAFETY: the scalar lanes need no particular CPU.
                    let pre = unsafe { TriAccel::prepare::<f32>(ray, true, &cx) };
                    for first in 0..tris.len() {
                        let len = 1 + (first * 7 + 3) % 4;
                        let block = &tris[first..(first + len).min(tris.len())];
                        // The block in blocks of its own, numbered from 0, its first record
                        // starting one, as a leaf's does.
                        let blocks = Blocks::from_records(block).unwrap();
                        let tfar = if first % 3 == 0 { f32::INFINITY } else { 1.0 };
                        for any in [false, true] {
                            let start = HitLanes {
                                t: tfar,
                                u: 0.0,
                                v: 0.0,
                                id: NO_HIT,
                                pending: false,
                            };
                            let (mut one, mut lanes) = (start, start);
                            let mut hit_one = false;
                            for (k, tri) in block.iter().enumerate() {
                                // SAFETY: the scalar lanes need no particular CPU.
                                hit_one |= unsafe {
                                    tri.intersect::<f32, false, false>(
                                        k as u32, ray, &pre, &mut one, true, &cx,
                                    )
                                };
                                if any && hit_one {
                                    break;
                                }
                            }
                            let call = BlockCall {
                                block,
                                blocks: &blocks,
                                ray,
                                pre: &pre,
                                cx: &cx,
                            };
                            let hit_lanes = block_test(&call, &mut lanes, any);
                            // After an occlusion hit, what is pending does not matter: the
                            // walk ends there.
                            let bits = |h: &HitLanes<f32>| {
                                let pending = h.pending && !(any && hit_one);
                                (h.t.to_bits(), h.u.to_bits(), h.v.to_bits(), h.id, pending)
                            };
                            assert_eq!(hit_one, hit_lanes, "{ray:?} at {first}");
                            assert_eq!(bits(&one), bits(&lanes), "{ray:?} at {first}, any {any}");
                            seen[0] += hit_one as usize;
                            seen[1] += one.pending as usize;
                            seen[2] += (block.len() > 1 && hit_one) as usize;
                        }
                    }
                }
            }
        }
        // The cases reach hits, edges left pending and blocks of several records.
        assert!(seen.iter().all(|&n| n > 100), "{seen:?}");
    }

    /// A block's filler ([`Primitive::filler`]) is never reported, nor left near an edge: in
    /// the lane after a record the ray misses, a triangle the ray hits (in the same lane without
    /// being made filler) is not hit once it is filler.
    #[test]
    fn filler_is_never_hit() {
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        let (tris, rays, bounds) = cases(&mut rng, false);
        let far = Vec3::splat(1e4);
        let missed = TriAccel::new([far, far + Vec3::X, far + Vec3::Y], 0, 0).unwrap();
        let cx = Context {
            meshes: &[],
            bounds,
            axis_aligned_path: false,
        };
        let start = HitLanes {
            t: f32::INFINITY,
            u: 0.0,
            v: 0.0,
            id: NO_HIT,
            pending: false,
        };
        let mut tested = 0;
        for ray in &rays {
            // SAFETY: the scalar lanes need no particular CPU.
            let pre = unsafe { TriAccel::prepare::<f32>(ray, true, &cx) };
            for tri in &tris {
                let pair = [missed, *tri];
                let real = Blocks::from_records(&pair).unwrap();
                let call = |blocks| BlockCall {
                    block: &pair,
                    blocks,
                    ray,
                    pre: &pre,
                    cx: &cx,
                };
                let mut hit = start;
                if !block_test(&call(&real), &mut hit, false) {
                    continue;
                }
                tested += 1;
                let filler = Blocks::from_records(&[missed, tri.filler()]).unwrap();
                let mut hit = start;
                // Both lanes tested, the second holding filler.
                assert!(!block_test(&call(&filler), &mut hit, false), "{ray:?}");
                assert!(hit.id == NO_HIT && !hit.pending, "{ray:?}");
            }
        }
        assert!(tested > 100, "{tested}");
    }

    /// The arguments of one [`TriAccel::intersect_lanes`] call.
    struct BlockCall<'a> {
        block: &'a [TriAccel],
        blocks: &'a Blocks<TriAccel>,
        ray: &'a RayLanes<f32>,
        pre: &'a RayScale<f32>,
        cx: &'a Context<'a>,
    }

    /// The call in lanes `B`.
    ///
    /// # Safety
    /// `B`'s instruction set must be available.
    #[inline(always)]
    unsafe fn run<B: Lanes>(c: &BlockCall<'_>, hit: &mut HitLanes<f32>, any: bool) -> bool {
        let (b, len, ray, pre, cx) = (c.blocks, c.block.len(), c.ray, c.pre, c.cx);
        // Called, not taken as a pointer: each call is inlined into the caller's instruction set.
        // SAFETY: under the caller's ISA contract.
        unsafe {
            if any {
                TriAccel::intersect_lanes::<B, true, false>(b, 0, len, ray, pre, hit, cx)
            } else {
                TriAccel::intersect_lanes::<B, false, false>(b, 0, len, ray, pre, hit, cx)
            }
        }
    }

    /// The call in the lanes of four this CPU has (SSE4.1), else in the scalar lanes.
    fn block_test(c: &BlockCall<'_>, hit: &mut HitLanes<f32>, any: bool) -> bool {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("sse4.1") {
            #[target_feature(enable = "sse4.1")]
            unsafe fn sse(c: &BlockCall<'_>, hit: &mut HitLanes<f32>, any: bool) -> bool {
                // SAFETY: compiled with SSE4.1, which the caller checked.
                unsafe { run::<std::arch::x86_64::__m128>(c, hit, any) }
            }
            // SAFETY: checked just above.
            return unsafe { sse(c, hit, any) };
        }
        // SAFETY: the scalar lanes need no particular CPU.
        unsafe { run::<f32>(c, hit, any) }
    }
}
