//! Woop, Benthin and Wald 2013, "Watertight Ray/Triangle Intersection" (JCGT 2(1)): the vertices
//! are moved into a frame where the ray starts at the origin and runs along +z (a permutation of
//! the axes putting the ray's dominant component last, then a shear), and the hit test is the
//! signs of three 2-D edge functions there. A vertex shared by two triangles goes through the
//! very same operations in both, and an edge's function is the same products subtracted the
//! other way round, so its sign flips exactly: no ray passes between two triangles sharing an
//! edge or a vertex. An edge function that rounds to exactly zero is evaluated again in double
//! precision (exact for these products), so a ray grazing an edge is decided by the edge's true
//! side.
//!
//! Each lane has its own permutation, from its own direction: the packet's lanes run the single
//! ray's arithmetic, selected per lane, so packets and single rays agree bit for bit.

use super::primitive::{Context, Primitive, accept, corners_axis_aligned};
use super::{HitLanes, Lanes, RayLanes, none_left};
use crate::geometry::TriVerts;
use crate::geometry::triverts::normal_of;
use glam::Vec3;

/// One axis index per lane, as two masks: `is0` where it is 0, `is1` where it is 1, else 2.
#[derive(Clone, Copy)]
pub struct Axis<L: Lanes> {
    is0: L::Mask,
    is1: L::Mask,
}

impl<L: Lanes> Axis<L> {
    /// Component `self` of `v`, per lane.
    #[inline(always)]
    unsafe fn pick(&self, v: &[L; 3]) -> L {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe { L::select(self.is0, v[0], L::select(self.is1, v[1], v[2])) }
    }
}

/// The per-ray frame: the axes `kx`, `ky`, `kz` (`kz` the direction's dominant one), the shear
/// `(dx/dz, dy/dz, 1/dz)` and the origin in permuted order.
#[derive(Clone, Copy)]
pub struct Shear<L: Lanes> {
    k: [Axis<L>; 3],
    /// The permutation when every active lane has the same one (a coherent packet, a single
    /// ray): vertex components are then picked by index instead of by two selects each.
    uniform: Option<[usize; 3]>,
    s: [L; 3],
    o: [L; 3],
}

/// The axis index every lane of `lanes` has in `a`, if they agree.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
unsafe fn common<L: Lanes>(a: &Axis<L>, lanes: u32) -> Option<usize> {
    // SAFETY: lane operations under the caller's ISA contract.
    let (b0, b1) = unsafe { (L::mask_bits(a.is0) & lanes, L::mask_bits(a.is1) & lanes) };
    match (b0, b1) {
        (b, 0) if b == lanes => Some(0),
        (0, b) if b == lanes => Some(1),
        (0, 0) => Some(2),
        _ => None,
    }
}

/// `(U, V, W)` of the lanes `lanes` again in double precision from the sheared 2-D vertices
/// `a`, `b`, `c`: a product of two floats is exact in f64, so the sign is the true one. A value
/// too small for f32 keeps its sign as the smallest denormal.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
// Inlined like the kernel, though rarely run: out of line it would be compiled without the
// caller's instruction set, and every lane operation in it would become a call.
#[inline(always)]
unsafe fn refine<L: Lanes>(lanes: u32, xy: [L; 6], uvw: &mut [L; 3]) {
    // SAFETY: stores and loads of `WIDTH <= 16` floats into 16-float arrays, under the caller's
    // ISA contract.
    unsafe {
        let mut c = [[0f32; 16]; 6];
        let mut e = [[0f32; 16]; 3];
        for (x, a) in xy.iter().zip(c.iter_mut()) {
            x.store(a.as_mut_ptr());
        }
        for (x, a) in uvw.iter().zip(e.iter_mut()) {
            x.store(a.as_mut_ptr());
        }
        let mut bits = lanes;
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let f = |j: usize| c[j][i] as f64;
            let (ax, ay, bx, by, cx, cy) = (f(0), f(1), f(2), f(3), f(4), f(5));
            let exact = [cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax];
            for (j, &x) in exact.iter().enumerate() {
                let r = x as f32;
                let tiny = f32::from_bits(1);
                e[j][i] = match (r == 0.0, x > 0.0, x < 0.0) {
                    (true, true, _) => tiny,
                    (true, _, true) => -tiny,
                    _ => r,
                };
            }
        }
        for (x, a) in uvw.iter_mut().zip(e.iter()) {
            *x = L::load(a.as_ptr());
        }
    }
}

/// Vertex `p` relative to the ray origin, in the ray's permuted frame. Picked by index or by
/// selects, each lane gets the same floats.
///
/// A function, not a closure in the kernel, and no `array::from_fn` or `map`: those are
/// compiled on their own when not inlined, without the caller's instruction set, and every lane
/// operation in them becomes a call.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
unsafe fn rel<L: Lanes>(p: &[f32; 3], sh: &Shear<L>) -> [L; 3] {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let s = match sh.uniform {
            Some(k) => [L::splat(p[k[0]]), L::splat(p[k[1]]), L::splat(p[k[2]])],
            None => {
                let s = [L::splat(p[0]), L::splat(p[1]), L::splat(p[2])];
                [sh.k[0].pick(&s), sh.k[1].pick(&s), sh.k[2].pick(&s)]
            }
        };
        [s[0].sub(sh.o[0]), s[1].sub(sh.o[1]), s[2].sub(sh.o[2])]
    }
}

/// `m ? a : b` for masks.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
unsafe fn mask_select<L: Lanes>(m: L::Mask, a: L::Mask, b: L::Mask) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { L::mask_or(L::mask_and(m, a), L::mask_andnot(b, m)) }
}

// SAFETY: `TriVerts` is `repr(C)`, `f32`s and `u32`s, its size their sum (asserted where it is
// defined).
unsafe impl Primitive for TriVerts {
    type RayPre<L: Lanes> = Shear<L>;

    fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriVerts> {
        TriVerts::new(p, prim_id, geom_id)
    }
    fn prim_id(&self) -> u32 {
        self.prim_id
    }
    fn geom_id(&self) -> u32 {
        self.geom_id
    }
    fn normal(&self) -> [f32; 3] {
        let p = self.corners();
        normal_of(p[1] - p[0], p[2] - p[0])
    }
    fn is_axis_aligned(&self) -> bool {
        corners_axis_aligned(&self.corners())
    }

    #[inline(always)]
    unsafe fn prepare<L: Lanes>(ray: &RayLanes<L>, active: L::Mask, _: &Context<'_>) -> Shear<L> {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            let d = &ray.dir;
            let a = [d[0].abs(), d[1].abs(), d[2].abs()];
            let all = L::mask_from_bits(u32::MAX);
            // kz: the dominant axis, ties to the lower one.
            let z0 = L::mask_and(a[1].le(a[0]), a[2].le(a[0]));
            let z1 = L::mask_andnot(a[2].le(a[1]), z0);
            let z2 = L::mask_andnot(L::mask_andnot(all, z0), z1);
            let kz = Axis::<L> { is0: z0, is1: z1 };
            // kx = kz + 1, ky = kz + 2 (mod 3), swapped where d[kz] < 0 to keep the winding.
            let (kx, ky) = (
                Axis::<L> { is0: z2, is1: z0 },
                Axis::<L> { is0: z1, is1: z2 },
            );
            let dz = kz.pick(d);
            let swap = dz.lt(L::splat(0.0));
            let kx2 = Axis {
                is0: mask_select::<L>(swap, ky.is0, kx.is0),
                is1: mask_select::<L>(swap, ky.is1, kx.is1),
            };
            let ky2 = Axis {
                is0: mask_select::<L>(swap, kx.is0, ky.is0),
                is1: mask_select::<L>(swap, kx.is1, ky.is1),
            };
            let k = [kx2, ky2, kz];
            let lanes = L::mask_bits(active);
            let uniform = match k.map(|k| common(&k, lanes)) {
                [Some(x), Some(y), Some(z)] if lanes != 0 => Some([x, y, z]),
                _ => None,
            };
            Shear {
                uniform,
                s: [
                    kx2.pick(d).div(dz),
                    ky2.pick(d).div(dz),
                    L::splat(1.0).div(dz),
                ],
                o: [
                    k[0].pick(&ray.org),
                    k[1].pick(&ray.org),
                    k[2].pick(&ray.org),
                ],
                k,
            }
        }
    }

    #[inline(always)]
    /// The shear decides every edge alike in both triangles: nothing is left pending, and
    /// `EXACT` changes nothing.
    unsafe fn intersect<L: Lanes, const ANY: bool, const EXACT: bool>(
        &self,
        id: u32,
        ray: &RayLanes<L>,
        sh: &Shear<L>,
        hit: &mut HitLanes<L>,
        active: L::Mask,
        _: &Context<'_>,
    ) -> L::Mask {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            // A vertex relative to the ray origin, in the permuted frame.
            let (a, b, c) = (
                rel(&self.v[0], sh),
                rel(&self.v[1], sh),
                rel(&self.v[2], sh),
            );
            let (sx, sy) = (sh.s[0], sh.s[1]);
            let ax = a[0].sub(sx.mul(a[2]));
            let ay = a[1].sub(sy.mul(a[2]));
            let bx = b[0].sub(sx.mul(b[2]));
            let by = b[1].sub(sy.mul(b[2]));
            let cx = c[0].sub(sx.mul(c[2]));
            let cy = c[1].sub(sy.mul(c[2]));
            let mut uvw = [
                cx.mul(by).sub(cy.mul(bx)),
                ax.mul(cy).sub(ay.mul(cx)),
                bx.mul(ay).sub(by.mul(ax)),
            ];
            let zero = L::splat(0.0);
            let on_edge = L::mask_or(
                uvw[0].eq(zero),
                L::mask_or(uvw[1].eq(zero), uvw[2].eq(zero)),
            );
            let on_edge = L::mask_bits(L::mask_and(on_edge, active));
            if on_edge != 0 {
                refine::<L>(on_edge, [ax, ay, bx, by, cx, cy], &mut uvw);
            }
            let [u, v, w] = uvw;
            let neg = L::mask_or(u.lt(zero), L::mask_or(v.lt(zero), w.lt(zero)));
            let pos = L::mask_or(zero.lt(u), L::mask_or(zero.lt(v), zero.lt(w)));
            let det = u.add(v).add(w);
            let m = L::mask_and(L::mask_andnot(active, L::mask_and(neg, pos)), det.nonzero());
            if none_left::<L>(m) {
                return m;
            }
            let sz = sh.s[2];
            let t = u
                .mul(sz.mul(a[2]))
                .add(v.mul(sz.mul(b[2])))
                .add(w.mul(sz.mul(c[2])));
            let rdet = L::splat(1.0).div(det);
            accept::<L, ANY, true>(m, t.mul(rdet), v.mul(rdet), w.mul(rdet), id, ray, hit)
        }
    }
}
