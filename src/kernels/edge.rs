//! The decision near an edge, for the tests that compute their edge terms from a per-triangle
//! record (TriAccel): a bound on the terms' rounding, and where a term lies within its bound of
//! zero, a decision that both triangles of the edge take alike (`docs/math.md`, sections 2.3
//! and 2.4).
//!
//! The two triangles of a shared edge round their edge terms independently, from different
//! records; their error grows with the ray's length against the triangle's size (about
//! `2^-24 * |o - p| / altitude` in barycentric units). A fixed tolerance covers short rays only,
//! and a long ray through the edge may be rejected by both (a crack). So each test bounds its
//! terms' error from the operands' magnitudes: a lane whose three terms are all beyond their
//! bound on the inside hits, a lane with a term beyond it on the outside misses, as the paper's
//! test decides them; the few lanes left in between are decided here, from the triangle's
//! corners in double precision, by the signs of the three edges' triple products. Each edge's
//! product is computed from its two corners in the edge's direction, so the other triangle of
//! the edge computes the same value negated, bit for bit: exactly one of the two takes the ray
//! (both when it is zero). A term decided by the bound agrees with that product, whose own error
//! (about 2^-29 of the bound) the bound's constant covers.

use super::Lanes;
use super::primitive::{Context, HitLanes, RayLanes};
use crate::geometry::Aabb;
use glam::{DVec3, Vec3};

/// The bounds' constant, in units of the ray's largest direction component, for each test's
/// bound on its edge terms (`docs/math.md` section 2.4): 96 units of 2^-24, where the first-order
/// bounds there are 54 to 75; the rest covers second-order terms and the double-precision
/// decision's own error.
pub const EDGE_BOUND: f32 = 96.0 / 16_777_216.0;

/// The per-ray factors of the bounds: `EDGE_BOUND * max|d|` (`near`), and that times the
/// largest component of `p - o` for any corner `p` in the scene's box (`far`), which bounds
/// the origin's distance to every vertex a test meets (`Q` of `docs/math.md` section 2.4) once
/// per ray instead of once per test.
#[derive(Clone, Copy)]
pub struct RayScale<L> {
    pub near: L,
    pub far: L,
}

/// The [`RayScale`] of the rays of `ray`, for the triangles in the box `b`.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn ray_scale<L: Lanes>(ray: &RayLanes<L>, b: &Aabb) -> RayScale<L> {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let (o, d) = (&ray.org, &ray.dir);
        let dm = d[0].abs().max(d[1].abs()).max(d[2].abs());
        let mut q = L::splat(0.0);
        for (a, &oa) in o.iter().enumerate() {
            let lo = L::splat(b.min[a]).sub(oa).abs();
            let hi = L::splat(b.max[a]).sub(oa).abs();
            q = q.max(lo).max(hi);
        }
        let near = dm.mul(L::splat(EDGE_BOUND));
        // Rounded up by an ulp or so beyond the distances' own rounding, for the bound.
        let far = near.mul(q).mul(L::splat(1.0 + 4.0 * f32::EPSILON));
        RayScale { near, far }
    }
}

/// Of the three edge terms `a`, `b`, `c` (each times `s`, a [`Lanes::sign`] that makes them
/// positive inside), the smallest: NaN where any term is, since `c` (the last, computed from the
/// other two and the determinant) is then NaN, and `min` keeps its second operand's NaN.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn least<L: Lanes>(a: L, b: L, c: L, s: L) -> L {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { a.xor(s).min(b.xor(s)).min(c.xor(s)) }
}

/// Of the lanes `m` that may hit triangle `prim_id` of mesh `geom_id`, those the test takes
/// now. `unsure` (within the bound of an edge): with `EXACT`, decided here ([`settle`]); without,
/// added to `hit.pending` for the caller's exact pass and left out.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn defer_or_settle<L: Lanes, const EXACT: bool>(
    m: L::Mask,
    unsure: L::Mask,
    prim_id: u32,
    geom_id: u32,
    ray: &RayLanes<L>,
    hit: &mut HitLanes<L>,
    cx: &Context<'_>,
) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        if EXACT {
            if L::any(unsure) {
                return settle::<L>(m, unsure, prim_id, geom_id, ray, cx);
            }
            m
        } else {
            defer::<L>(m, unsure, hit)
        }
    }
}

/// The lanes `unsure` (within the bound of an edge) added to `hit.pending` for the caller's
/// exact pass, and left out of `m`.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn defer<L: Lanes>(m: L::Mask, unsure: L::Mask, hit: &mut HitLanes<L>) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        hit.pending = L::mask_or(hit.pending, unsure);
        L::mask_andnot(m, unsure)
    }
}

/// Of the lanes `m` that may hit triangle `prim_id` of mesh `geom_id`, those that do: the lanes
/// of `m` not in `unsure` (decided by the bound), and those of `unsure` whose ray passes
/// through the triangle by [`exact_inside`].
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn settle<L: Lanes>(
    m: L::Mask,
    unsure: L::Mask,
    prim_id: u32,
    geom_id: u32,
    ray: &RayLanes<L>,
    cx: &Context<'_>,
) -> L::Mask {
    // SAFETY: under the caller's ISA contract.
    unsafe { settle_by::<L>(m, unsure, |_| [geom_id, prim_id], ray, cx) }
}

/// [`settle`] with the triangle of each lane named by `ids`: lane `k`'s is triangle `ids(k)[1]`
/// of mesh `ids(k)[0]` (one triangle in every lane for a packet's test, one per lane for a
/// ray against a block of records).
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn settle_by<L: Lanes>(
    m: L::Mask,
    unsure: L::Mask,
    ids: impl Fn(usize) -> [u32; 2],
    ray: &RayLanes<L>,
    cx: &Context<'_>,
) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract; `L::WIDTH <= 16` floats are
    // stored into arrays of 16.
    unsafe {
        let mut lanes = [[0.0f32; 16]; 6];
        for (a, x) in lanes.iter_mut().zip(ray.org.iter().chain(&ray.dir)) {
            x.store(a.as_mut_ptr());
        }
        let inside = decide(&ids, &lanes, L::mask_bits(unsure), cx);
        L::mask_or(L::mask_andnot(m, unsure), L::mask_from_bits(inside))
    }
}

/// The lanes of `bits` whose ray (`lanes`: org x, y, z, dir x, y, z) passes through its
/// triangle (`ids`, as [`settle_by`]'s). Out of line: it runs for the few lanes near an edge,
/// and holds no lane type.
#[inline(never)]
#[cold]
fn decide(
    ids: &impl Fn(usize) -> [u32; 2],
    lanes: &[[f32; 16]; 6],
    mut bits: u32,
    cx: &Context<'_>,
) -> u32 {
    let mut inside = 0;
    while bits != 0 {
        let k = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        crate::traverse::stats::bump(|s| s.edge_decisions += 1);
        let [geom_id, prim_id] = ids(k);
        let org = Vec3::new(lanes[0][k], lanes[1][k], lanes[2][k]);
        let dir = Vec3::new(lanes[3][k], lanes[4][k], lanes[5][k]);
        if exact_inside(&cx.corners(geom_id, prim_id), org, dir) {
            inside |= 1 << k;
        }
    }
    inside
}

/// Whether the line `org + t dir` passes through triangle `p`, edges included: the signs of the
/// triple products `dir . (a - o) x (b - o)` of its three edges `(a, b)` (each the weight of
/// the opposite corner, times the same factor) agree, and are not all zero (a line in the
/// triangle's plane). The corners' differences to the origin are taken in double precision
/// (exact for two floats within 2^29 of each other, and in any case the same for every
/// triangle of a corner); each sign is then exact (double precision, and exact expansions where
/// that is too close to call), so that the triangles around a corner the line passes through
/// exactly all take it.
pub fn exact_inside(p: &[Vec3; 3], org: Vec3, dir: Vec3) -> bool {
    let (o, d) = (org.as_dvec3(), dir.as_dvec3());
    let q = [
        p[0].as_dvec3() - o,
        p[1].as_dvec3() - o,
        p[2].as_dvec3() - o,
    ];
    let s = [
        edge_sign(d, q[1], q[2]),
        edge_sign(d, q[2], q[0]),
        edge_sign(d, q[0], q[1]),
    ];
    let nonneg = s.iter().all(|&x| x >= 0.0);
    let nonpos = s.iter().all(|&x| x <= 0.0);
    (nonneg || nonpos) && s.iter().any(|&x| x != 0.0)
}

/// A number with the exact sign of `d . (a x b)` (zero where it is zero). Evaluated in double
/// precision first; where that result is within its rounding bound of zero, again exactly, as
/// a sum of non-overlapping doubles (Shewchuk's expansions). Swapping `a` and `b` negates every
/// step of both, so the two triangles of an edge get opposite signs.
fn edge_sign(d: DVec3, a: DVec3, b: DVec3) -> f64 {
    let cx = a.y * b.z - b.y * a.z;
    let cy = a.z * b.x - b.z * a.x;
    let cz = a.x * b.y - b.x * a.y;
    let t = d.x * cx + d.y * cy + d.z * cz;
    // The sum of the magnitudes of the six triple products: the rounding of `t` is below 8
    // units of 2^-53 of it (four roundings deep), so beyond 2^-48 of it the sign is right.
    let size = d.x.abs() * (a.y * b.z).abs()
        + d.x.abs() * (b.y * a.z).abs()
        + (d.y.abs() * (a.z * b.x).abs() + d.y.abs() * (b.z * a.x).abs())
        + (d.z.abs() * (a.x * b.y).abs() + d.z.abs() * (b.x * a.y).abs());
    if t.abs() > size * (1.0 / 281_474_976_710_656.0) {
        return t;
    }
    exact_sign(d, a, b)
}

/// The exact sign of `d . (a x b)`: each of the six triple products split into four exact terms
/// (two products of two doubles, each a rounded product and its error), summed without
/// rounding into an expansion, whose largest term has the sum's sign. Doubles from floats
/// neither overflow nor leave the normal range here (|x| < 2^130, products of three floats'
/// differences above 2^-450).
#[cold]
fn exact_sign(d: DVec3, a: DVec3, b: DVec3) -> f64 {
    let terms = [
        (d.x, a.y, b.z),
        (-d.x, b.y, a.z),
        (d.y, a.z, b.x),
        (-d.y, b.z, a.x),
        (d.z, a.x, b.y),
        (-d.z, b.x, a.y),
    ];
    let mut e = [0.0f64; 25];
    let mut len = 0;
    for (k, x, y) in terms {
        let (p, pe) = two_product(x, y);
        for h in [p, pe] {
            let (q, qe) = two_product(k, h);
            for g in [q, qe] {
                len = grow(&mut e, len, g);
            }
        }
    }
    e[..len]
        .iter()
        .rev()
        .copied()
        .find(|&x| x != 0.0)
        .unwrap_or(0.0)
}

/// `a * b` as a rounded product and its exact error.
#[inline]
fn two_product(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// `a + b` as a rounded sum and its exact error (Knuth).
#[inline]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bv = s - a;
    let av = s - bv;
    (s, (a - av) + (b - bv))
}

/// Adds `b` to the expansion `e[..len]` (non-overlapping, increasing magnitude) without
/// rounding; returns the new length (Shewchuk's Grow-Expansion).
fn grow(e: &mut [f64; 25], len: usize, b: f64) -> usize {
    let mut q = b;
    for x in e[..len].iter_mut() {
        let (s, err) = two_sum(q, *x);
        *x = err;
        q = s;
    }
    e[len] = q;
    len + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_triangles_of_an_edge_get_opposite_signs() {
        let d = DVec3::new(0.3, -0.7, 1.1);
        let a = DVec3::new(1.0 / 3.0, 2.0 / 7.0, -5.0 / 11.0);
        let b = DVec3::new(-3.0 / 13.0, 1.0 / 17.0, 7.0 / 19.0);
        assert_eq!(
            edge_sign(d, a, b).to_bits(),
            (-edge_sign(d, b, a)).to_bits()
        );
        // A line through `a` (d parallel to a): exactly zero, however it rounds in doubles.
        let a = DVec3::new(0.1f32 as f64, 0.7f32 as f64, -0.3f32 as f64) * 3.0;
        assert_eq!(edge_sign(a, a, b), 0.0);
        assert_eq!(exact_sign(a, a, b), 0.0);
    }

    #[test]
    fn the_exact_sign_agrees_with_rational_arithmetic_on_near_zero_products() {
        // d . (a x b) = 2^-60 exactly, far below the doubles' rounding of the products (~2^-52).
        let d = DVec3::new(1.0, 0.0, 0.0);
        let a = DVec3::new(0.0, 1.0 + 2f64.powi(-30), 1.0);
        let b = DVec3::new(0.0, 1.0, 1.0 - 2f64.powi(-30));
        // (1 + e)(1 - e) - 1 = -e^2 = -2^-60.
        assert!(exact_sign(d, a, b) < 0.0);
        assert!(edge_sign(d, a, b) < 0.0);
        assert!(exact_sign(d, b, a) > 0.0);
    }

    #[test]
    fn a_ray_through_a_shared_edge_hits_exactly_one_side_or_both() {
        // The quad (0,0,0) (1,0,0) (1,1,0) (0,1,0) split along its diagonal; rays through
        // points of the diagonal from far away.
        let v = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let (a, b) = ([v[0], v[1], v[2]], [v[0], v[2], v[3]]);
        let org = Vec3::new(1e4, -3e3, 7e4);
        for i in 0..1000 {
            let s = i as f32 / 999.0;
            let dir = Vec3::new(s, s, 0.0) - org;
            assert!(
                exact_inside(&a, org, dir) || exact_inside(&b, org, dir),
                "{s}"
            );
        }
    }
}
