//! TriAccel: each triangle precomputed into 48 bytes (the paper's section 1, restated in
//! `docs/math.md`). The plane is stored scaled so that its dominant component `w` is 1, the edges
//! pre-divided by `n[w]`; the hit test then needs no division until a ray has passed the aperture
//! test.
//!
//! One departure from the paper: where it stores the plane's offset `np = nu*pu + nv*pv + pw`,
//! the record stores the vertex's own `pw`, and the kernel measures the ray origin's distance to
//! the plane from the vertex, `(pw - ow) + nu*(pu - ou) + nv*(pv - ov)`. The paper's
//! `np - (ow + nu*ou + nv*ov)` subtracts two numbers as large as the coordinates, so far from
//! the origin t loses as many bits as the coordinates have above the triangle's size; the
//! differences to the vertex are exact or nearly so, and the edge terms need `pu - ou` and
//! `pv - ov` anyway. Same size, one subtraction more.

use glam::Vec3;

/// `ci` bits: `w` (the projection axis) in bits 0-1.
pub const CI_W_MASK: u32 = 0b11;
/// `ci` bit: the triangle is axis-aligned (`nu == nv == 0`): the kernel's cheaper path.
pub const CI_AXIS_ALIGNED: u32 = 1 << 2;
/// `ci` bit: `n[w] < 0`; recovers the sign of the geometric normal, which the scaling drops.
pub const CI_NEG_NW: u32 = 1 << 3;
/// `ci` bits 16-30: the edge scale, `|e0u| + |e0v| + |e1u| + |e1v|` rounded up to a float with
/// 7 bits of mantissa, stored as that float's bits 16-30, so that
/// `f32::from_bits(ci & CI_EDGE_SCALE)` is it. The kernel's bound on the rounding of its edge
/// terms grows with it (see `kernels::edge`).
pub const CI_EDGE_SCALE: u32 = 0x7FFF << 16;

/// `(u, v)` for each projection axis `w`, with `u < v`.
pub const UV_OF_W: [(usize, usize); 3] = [(1, 2), (0, 2), (0, 1)];

/// The 48-byte per-triangle record of the paper.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriAccel {
    /// Plane: `n[u]/n[w]`, `n[v]/n[w]` (`n[w]` scaled to 1).
    pub nu: f32,
    pub nv: f32,
    /// Vertex `p = v0`: its `w` coordinate, in place of the paper's plane offset `np` (which is
    /// `nu*pu + nv*pv + pw`; see the module's doc), then its `u` and `v`.
    pub pw: f32,
    pub pu: f32,
    pub pv: f32,
    /// Edges `e0 = v1 - v0`, `e1 = v2 - v0` in the (u, v) plane, times `s / n[w]`.
    pub e0u: f32,
    pub e0v: f32,
    pub e1u: f32,
    pub e1v: f32,
    /// `w`, flags ([`CI_W_MASK`], [`CI_AXIS_ALIGNED`], [`CI_NEG_NW`]) and the edge scale
    /// ([`CI_EDGE_SCALE`]).
    pub ci: u32,
    /// The two padding words of the paper's 40 -> 48 bytes carry the ids.
    pub prim_id: u32,
    pub geom_id: u32,
}

const _: () = assert!(std::mem::size_of::<TriAccel>() == 48);

impl TriAccel {
    /// Precomputes a triangle. `None` for a triangle that cannot be hit (zero area or non-finite
    /// in single precision), which the scene keeps out of the kd-tree.
    pub fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<TriAccel> {
        if !crate::geometry::mesh::is_valid_triangle(&p) {
            return None;
        }
        // Edges and normal in double precision: the record is rounded once, at the end.
        let d = |v: Vec3| v.as_dvec3();
        let (p0, e0, e1) = (d(p[0]), d(p[1]) - d(p[0]), d(p[2]) - d(p[0]));
        let n = e0.cross(e1);
        let a = n.abs();
        let w = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let (u, v) = UV_OF_W[w];
        let nw = n[w];
        let s = if w == 1 { -1.0 } else { 1.0 };
        let nu = n[u] / nw;
        let nv = n[v] / nw;
        let mut rec = TriAccel {
            nu: nu as f32,
            nv: nv as f32,
            pw: p0[w] as f32,
            pu: p0[u] as f32,
            pv: p0[v] as f32,
            e0u: (s * e0[u] / nw) as f32,
            e0v: (s * e0[v] / nw) as f32,
            e1u: (s * e1[u] / nw) as f32,
            e1v: (s * e1[v] / nw) as f32,
            ci: w as u32
                | if nu == 0.0 && nv == 0.0 {
                    CI_AXIS_ALIGNED
                } else {
                    0
                }
                | if nw < 0.0 { CI_NEG_NW } else { 0 },
            prim_id,
            geom_id,
        };
        let all_finite = [rec.nu, rec.nv, rec.e0u, rec.e0v, rec.e1u, rec.e1v]
            .iter()
            .all(|x| x.is_finite());
        // A triangle so thin that its pre-divided edges overflow or vanish in f32 is degenerate
        // for this kernel: it would report NaN or miss everywhere.
        let edges_ok =
            rec.e0u.abs().max(rec.e0v.abs()) > 0.0 && rec.e1u.abs().max(rec.e1v.abs()) > 0.0;
        if !(all_finite && edges_ok) {
            return None;
        }
        rec.ci |= edge_scale_bits(&rec)?;
        Some(rec)
    }

    /// The edge scale ([`CI_EDGE_SCALE`]): a power of two at least the sum of the record's
    /// edge coefficients' magnitudes.
    #[inline(always)]
    pub fn edge_scale(&self) -> f32 {
        f32::from_bits(self.ci & CI_EDGE_SCALE)
    }

    /// The projection axis `w` (0, 1 or 2).
    #[inline]
    pub fn w(&self) -> usize {
        (self.ci & CI_W_MASK) as usize
    }

    #[inline]
    pub fn is_axis_aligned(&self) -> bool {
        self.ci & CI_AXIS_ALIGNED != 0
    }

    /// Geometric normal, in the direction of `cross(v1 - v0, v2 - v0)`, scaled to `|n[w]| = 1`.
    ///
    /// Each component chosen by masks (`w`'s, then [`UV_OF_W`]'s `u`), neither written at an
    /// index nor branched on: the normal stays in registers on its way into a hit, and `w`,
    /// which varies from hit to hit, is no branch to mispredict.
    #[inline(always)]
    pub fn normal(&self) -> [f32; 3] {
        let w = self.w();
        let (u, _) = UV_OF_W[w];
        let sign = if self.ci & CI_NEG_NW != 0 {
            -1.0f32
        } else {
            1.0
        };
        let (s, nu, nv) = (sign, sign * self.nu, sign * self.nv);
        let pick = |yes: bool, a: f32, b: f32| {
            let m = 0u32.wrapping_sub(yes as u32);
            f32::from_bits(a.to_bits() & m | b.to_bits() & !m)
        };
        [0, 1, 2].map(|c| pick(c == w, s, pick(c == u, nu, nv)))
    }
}

/// The [`CI_EDGE_SCALE`] bits of `rec`: the least normal float with 7 bits of mantissa at least
/// `|e0u| + |e0v| + |e1u| + |e1v|`, its bits 16-30; `None` past the largest finite one (an edge
/// that thin is degenerate for the kernel's error bound).
fn edge_scale_bits(rec: &TriAccel) -> Option<u32> {
    // Exact in f64: four floats' magnitudes.
    let k = [rec.e0u, rec.e0v, rec.e1u, rec.e1v]
        .iter()
        .map(|x| x.abs() as f64)
        .sum::<f64>()
        .max(f32::MIN_POSITIVE as f64);
    // The least float at least k, then its low 16 bits rounded up into bit 16 (past the
    // largest finite float that is infinity, refused).
    let mut f = k as f32;
    if (f as f64) < k {
        f = f32::from_bits(f.to_bits() + 1);
    }
    let bits = (f.to_bits() + 0xFFFF) & CI_EDGE_SCALE;
    f32::from_bits(bits).is_finite().then_some(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_edge_scale_bounds_the_edge_coefficients_within_seven_bits() {
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..10_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = |s: u32| ((x >> s) & 0xFFFF) as f32 / 4096.0 - 8.0;
            let size = 10f32.powi((x % 9) as i32 - 4);
            let p = [
                Vec3::new(f(0), f(16), f(32)) * size,
                Vec3::new(f(48), f(8), f(24)) * size,
                Vec3::new(f(40), f(56), f(4)) * size,
            ];
            let Some(r) = TriAccel::new(p, 0, 0) else {
                continue;
            };
            let k = [r.e0u, r.e0v, r.e1u, r.e1v]
                .iter()
                .map(|c| c.abs() as f64)
                .sum::<f64>();
            let s = r.edge_scale() as f64;
            assert!(s >= k && s <= k * (1.0 + 1.0 / 64.0), "{s} against {k}");
            // The other bits of ci are untouched.
            assert_eq!(r.ci & !CI_EDGE_SCALE & !0xF, 0);
        }
    }
}
