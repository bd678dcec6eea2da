//! Kernels: the ray/triangle tests, written once over [`Lanes`] — a small SIMD-lane trait — and
//! instantiated for each width: `f32` (scalar, 1 lane) here, SSE4.1, AVX2 and AVX-512 in their
//! own modules. Only the lane implementations and the dispatch hold `unsafe` intrinsics.

#[cfg(target_arch = "x86_64")]
pub mod avx2;
#[cfg(target_arch = "x86_64")]
pub mod avx512;
pub mod blocks;
pub mod cost;
pub mod dispatch;
pub mod edge;
pub(crate) mod intersector;
pub mod mailbox;
pub mod moller;
pub mod primitive;
pub mod projection;
pub mod scalar;
#[cfg(target_arch = "x86_64")]
pub mod sse;
pub mod triaccel;
pub mod watertight;

pub use blocks::Blocks;
pub use intersector::Intersector;
pub use primitive::{Context, HitLanes, NO_HIT, Primitive, RayLanes};

/// A vector of `WIDTH` f32 lanes, with the mask and u32-id vectors of the same width.
///
/// # Safety
/// Implementations for SIMD types may only be called on a CPU that has the instruction set, and
/// only from inside a function compiled with it (`#[target_feature]`), into which the
/// `#[inline(always)]` generic kernels are then inlined whole. That is the whole contract of
/// every method (plus valid pointers for the loads and stores).
#[allow(clippy::missing_safety_doc)]
pub unsafe trait Lanes: Copy {
    const WIDTH: usize;
    type Mask: Copy;
    type Ids: Copy;

    unsafe fn splat(x: f32) -> Self;
    /// Loads `WIDTH` floats (no alignment required).
    unsafe fn load(p: *const f32) -> Self;
    unsafe fn store(self, p: *mut f32);
    unsafe fn add(self, o: Self) -> Self;
    unsafe fn sub(self, o: Self) -> Self;
    unsafe fn mul(self, o: Self) -> Self;
    unsafe fn div(self, o: Self) -> Self;
    /// `self <= o`, false where either is NaN.
    unsafe fn le(self, o: Self) -> Self::Mask;
    /// `self < o`, false where either is NaN.
    unsafe fn lt(self, o: Self) -> Self::Mask;
    /// `self == o`, false where either is NaN.
    unsafe fn eq(self, o: Self) -> Self::Mask;
    /// `self != 0`, false where NaN.
    unsafe fn nonzero(self) -> Self::Mask;
    /// The paper's branch-free aperture test, on four values: lanes where `a`, `b` and `c` have
    /// the sign bit of `s`, `NOT ((a XOR s) OR (b XOR s) OR (c XOR s))` on the sign.
    unsafe fn signs_agree(a: Self, b: Self, c: Self, s: Self) -> Self::Mask;
    /// `m ? a : b` per lane.
    unsafe fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// `self < o ? self : o`: `o` where either is NaN (the rule of SSE's `minps`, one
    /// instruction on every width; the box tests rely on it to skip an undefined slab).
    unsafe fn min(self, o: Self) -> Self;
    /// `self > o ? self : o`: `o` where either is NaN (`maxps`).
    unsafe fn max(self, o: Self) -> Self;
    unsafe fn mask_and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    unsafe fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// `a AND NOT b`.
    unsafe fn mask_andnot(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// The sign bit of each lane (so -0 and -NaN count), lane 0 in bit 0.
    unsafe fn sign_bits(self) -> u32;
    /// One bit per lane, lane 0 in bit 0 (movemask).
    unsafe fn mask_bits(m: Self::Mask) -> u32;
    unsafe fn mask_from_bits(bits: u32) -> Self::Mask;

    unsafe fn ids_splat(x: u32) -> Self::Ids;
    unsafe fn ids_load(p: *const u32) -> Self::Ids;
    unsafe fn ids_store(v: Self::Ids, p: *mut u32);
    /// Signed `a < b`: ids stay below `2^31`.
    unsafe fn ids_lt(a: Self::Ids, b: Self::Ids) -> Self::Mask;
    unsafe fn ids_eq(a: Self::Ids, b: Self::Ids) -> Self::Mask;
    unsafe fn ids_select(m: Self::Mask, a: Self::Ids, b: Self::Ids) -> Self::Ids;

    #[inline(always)]
    unsafe fn any(m: Self::Mask) -> bool {
        // SAFETY: forwarded to the implementation under the caller's contract.
        unsafe { Self::mask_bits(m) != 0 }
    }

    /// `|self|`: the sign bit cleared.
    unsafe fn abs(self) -> Self;
    /// `self`'s sign bit alone: `-0.0` where it is set, `+0.0` elsewhere.
    unsafe fn sign(self) -> Self;
    /// The bits of `self` XOR those of `o` (with `o` a [`Lanes::sign`]: `self` times that sign).
    unsafe fn xor(self, o: Self) -> Self;
    /// The bits of `self` AND those of `o` (`o` a mask: a field packed in a record's word).
    unsafe fn and(self, o: Self) -> Self;
}

/// Whether a kernel leaves early because no lane of `m` is left. Only for one lane (a single
/// ray), where the branch is well predicted and saves the rest of the test. Wider lanes run the
/// test to its end branch-free, as the paper's kernel does: whether any of 16 lanes is left
/// cannot be predicted, and the mispredicted exits cost more than the arithmetic they skip
/// (measured with the Embree bench on Bunny and sponza_column).
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn none_left<L: Lanes>(m: L::Mask) -> bool {
    // SAFETY: under the caller's ISA contract.
    L::WIDTH == 1 && unsafe { !L::any(m) }
}

/// [`Ray::is_valid`](crate::Ray::is_valid) per lane, for the packet walk: the same comparisons
/// on the same constants. The direction's largest component is found with [`Lanes::max`], whose NaN handling does not
/// matter: a NaN component already fails its own bound.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn valid_rays<L: Lanes>(org: &[L; 3], dir: &[L; 3], tnear: L, tfar: L) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let max = L::splat(crate::Ray::MAX_COMPONENT);
        let mut ok = tnear.le(tfar);
        for c in org.iter().chain(dir) {
            ok = L::mask_and(ok, c.abs().le(max));
        }
        let dm = dir[0].abs().max(dir[1].abs()).max(dir[2].abs());
        L::mask_and(ok, L::splat(crate::Ray::MIN_DIRECTION).le(dm))
    }
}

/// `*x`, read with one load of its own width that the compiler neither merges with its
/// neighbours' nor splits ([`crate::Ray`]'s and [`crate::Hit`]'s field-at-a-time copies: a
/// wider load spanning several recent smaller stores waits for them to reach the cache).
#[inline(always)]
pub fn read_once<T: Copy>(x: &T) -> T {
    // SAFETY: a read through a reference, aligned and valid for `T`.
    unsafe { std::ptr::read_volatile(x) }
}

/// Name of the kernel set in use: "avx512", "avx2", "sse4.1" or "scalar". When `KDRAY_ISA`
/// forces a width this CPU lacks (or an unknown one), scenes refuse to build and this says
/// "scalar".
pub fn isa_name() -> &'static str {
    dispatch::isa_or_scalar().name()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Ray;

    /// Values at and one ulp either side of each edge of the ray domain, and the non-finite ones.
    fn edge_values() -> Vec<f32> {
        let up = |x: f32| f32::from_bits(x.to_bits() + 1);
        let down = |x: f32| f32::from_bits(x.to_bits() - 1);
        let (max, min) = (Ray::MAX_COMPONENT, Ray::MIN_DIRECTION);
        let v = [
            0.0,
            1.0,
            1e-40,
            max,
            up(max),
            down(max),
            min,
            up(min),
            down(min),
            f32::MAX,
            f32::INFINITY,
            f32::NAN,
        ];
        v.iter().flat_map(|&x| [x, -x]).collect()
    }

    /// Whether the lane form under lanes `L` decides `r` as `Ray::is_valid` does.
    ///
    /// # Safety
    /// `L`'s instruction set must be available.
    unsafe fn agrees<L: Lanes>(r: &Ray) -> bool {
        // SAFETY: under the caller's contract; every lane holds the same ray.
        unsafe {
            let s = |x: f32| L::splat(x);
            let m = valid_rays(
                &r.org.map(s),
                &r.dir.map(s),
                L::splat(r.tnear),
                L::splat(r.tfar),
            );
            let all = (1u32 << L::WIDTH) - 1;
            L::mask_bits(m) == if r.is_valid() { all } else { 0 }
        }
    }

    #[test]
    fn the_lane_form_of_the_ray_domain_agrees_with_ray_is_valid() {
        let vals = edge_values();
        let mut rays = Vec::new();
        for &a in &vals {
            for &b in &vals {
                // Each edge value in each slot, beside another in the next slot.
                for slot in 0..8 {
                    let mut f = [0.25f32, -0.5, 2.0, 0.0, 1.0, 0.5, -0.125, 1.0];
                    f[slot] = a;
                    f[(slot + 1) % 8] = b;
                    rays.push(Ray {
                        org: [f[0], f[1], f[2]],
                        tnear: f[3],
                        dir: [f[4], f[5], f[6]],
                        tfar: f[7],
                    });
                }
            }
        }
        let valid = rays.iter().filter(|r| r.is_valid()).count();
        assert!(
            valid > 100 && valid < rays.len() - 100,
            "{valid} of {}",
            rays.len()
        );
        for r in &rays {
            // SAFETY: the scalar lanes need no particular CPU.
            assert!(unsafe { agrees::<f32>(r) }, "scalar lanes on {r:?}");
            #[cfg(target_arch = "x86_64")]
            {
                use std::arch::x86_64::*;
                if is_x86_feature_detected!("sse4.1") {
                    // SAFETY: checked just above.
                    assert!(unsafe { agrees::<__m128>(r) }, "sse4.1 lanes on {r:?}");
                }
                if is_x86_feature_detected!("avx2") {
                    // SAFETY: checked just above.
                    assert!(unsafe { agrees::<__m256>(r) }, "avx2 lanes on {r:?}");
                }
                if is_x86_feature_detected!("avx512f") {
                    // SAFETY: checked just above.
                    assert!(unsafe { agrees::<__m512>(r) }, "avx512 lanes on {r:?}");
                }
            }
        }
        // The edges themselves.
        let up = |x: f32| f32::from_bits(x.to_bits() + 1);
        let down = |x: f32| f32::from_bits(x.to_bits() - 1);
        let (max, min) = (Ray::MAX_COMPONENT, Ray::MIN_DIRECTION);
        assert_eq!(max, 2f32.powi(63));
        assert_eq!(min, 2f32.powi(-63));
        let ok = |org: [f32; 3], dir: [f32; 3]| Ray::new(org, dir).is_valid();
        assert!(ok([max, -max, 0.0], [-max, 0.0, 1e-45]));
        assert!(!ok([up(max), 0.0, 0.0], [1.0, 0.0, 0.0]));
        assert!(!ok([0.0; 3], [0.0, -up(max), 0.0]));
        assert!(ok([0.0; 3], [0.0, 0.0, -min]));
        assert!(!ok([0.0; 3], [down(min), -down(min), down(min)]));
        let mut point = Ray::new([0.0; 3], [1.0, 0.0, 0.0]);
        (point.tnear, point.tfar) = (3.0, 3.0);
        assert!(point.is_valid());
        point.tnear = up(3.0);
        assert!(!point.is_valid());
    }
}
