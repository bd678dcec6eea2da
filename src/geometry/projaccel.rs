//! Wald's 2004 TriAccel (PhD thesis, section 7.1), the projection test's own 48-byte record:
//! the plane scaled so that its dominant component `k` is 1, and the two barycentric edge
//! equations in the plane (u, v) perpendicular to `k`, so that a hit point's barycentrics are
//! two dot products.
//!
//! As in [`TriAccel`](super::TriAccel), the record keeps the vertex `a = v0` where Wald stores
//! the plane's and the edge equations' absolute offsets (`dot(n, a)/n[k]`, `b_d`, `c_d`), and
//! the kernel works relative to it: the offsets cancel large coordinates far from the origin,
//! the differences to the vertex do not.

use glam::{DVec3, Vec3};

/// `k` in bits 0-1 of [`ProjAccel::k`].
pub const K_MASK: u32 = 0b11;
/// Bit of [`ProjAccel::k`]: `n[k] < 0`, the sign the scaling drops (for the geometric normal).
pub const K_NEG_NK: u32 = 1 << 3;

/// `(u, v)` for each projection axis `k`: `((k + 1) % 3, (k + 2) % 3)`, as in Wald's thesis.
pub const UV_OF_K: [(usize, usize); 3] = [(1, 2), (2, 0), (0, 1)];

/// The 48-byte record: Wald's 40 bytes, the ids in its padding.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjAccel {
    /// Plane: `n[u]/n[k]`, `n[v]/n[k]` (`n[k]` scaled to 1).
    pub n_u: f32,
    pub n_v: f32,
    /// The vertex `a = v0`'s `k` coordinate (the plane passes through it).
    pub a_k: f32,
    /// The projection axis and [`K_NEG_NK`].
    pub k: u32,
    /// Edge equation giving the weight of `v1`: `beta = b_nu * (h_u - a_u) + b_nv * (h_v - a_v)`.
    pub b_nu: f32,
    pub b_nv: f32,
    /// The vertex's `u` coordinate.
    pub a_u: f32,
    pub prim_id: u32,
    /// Edge equation giving the weight of `v2`.
    pub c_nu: f32,
    pub c_nv: f32,
    /// The vertex's `v` coordinate.
    pub a_v: f32,
    pub geom_id: u32,
}

const _: () = assert!(std::mem::size_of::<ProjAccel>() == 48);

impl ProjAccel {
    /// Precomputed in double precision and rounded once; `None` for a triangle that is
    /// degenerate in single precision or whose coefficients overflow or vanish in f32.
    pub fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<ProjAccel> {
        if !crate::geometry::mesh::is_valid_triangle(&p) {
            return None;
        }
        let d = |v: Vec3| v.as_dvec3();
        let (a, b, c) = (d(p[0]), d(p[1]), d(p[2]));
        let n: DVec3 = (b - a).cross(c - a);
        let m = n.abs();
        let k = if m.x >= m.y && m.x >= m.z {
            0
        } else if m.y >= m.z {
            1
        } else {
            2
        };
        let (u, v) = UV_OF_K[k];
        let nk = n[k];
        // 2-D edges from v0 in the (u, v) plane; the hit h = v0 + beta*e1 + gamma*e2 there.
        let (e1u, e1v) = (b[u] - a[u], b[v] - a[v]);
        let (e2u, e2v) = (c[u] - a[u], c[v] - a[v]);
        let det = e1u * e2v - e1v * e2u;
        let (b_nu, b_nv) = (e2v / det, -e2u / det);
        let (c_nu, c_nv) = (-e1v / det, e1u / det);
        let rec = ProjAccel {
            n_u: (n[u] / nk) as f32,
            n_v: (n[v] / nk) as f32,
            a_k: a[k] as f32,
            k: k as u32 | if nk < 0.0 { K_NEG_NK } else { 0 },
            b_nu: b_nu as f32,
            b_nv: b_nv as f32,
            a_u: a[u] as f32,
            prim_id,
            c_nu: c_nu as f32,
            c_nv: c_nv as f32,
            a_v: a[v] as f32,
            geom_id,
        };
        let f = [rec.n_u, rec.n_v, rec.b_nu, rec.b_nv, rec.c_nu, rec.c_nv];
        let edges_ok =
            rec.b_nu.abs().max(rec.b_nv.abs()) > 0.0 && rec.c_nu.abs().max(rec.c_nv.abs()) > 0.0;
        (f.iter().all(|x| x.is_finite()) && edges_ok).then_some(rec)
    }

    /// The projection axis `k` (0, 1 or 2).
    #[inline]
    pub fn axis(&self) -> usize {
        (self.k & K_MASK) as usize
    }

    /// Geometric normal, in the direction of `cross(v1 - v0, v2 - v0)`, scaled to `|n[k]| = 1`.
    pub fn normal(&self) -> [f32; 3] {
        let k = self.axis();
        let (u, v) = UV_OF_K[k];
        let s = if self.k & K_NEG_NK != 0 { -1.0 } else { 1.0 };
        let mut n = [0.0f32; 3];
        n[u] = s * self.n_u;
        n[v] = s * self.n_v;
        n[k] = s;
        n
    }
}
