//! Kernels: the ray/triangle tests, written once over [`Lanes`] — a small SIMD-lane trait — and
//! instantiated for each width: `f32` (scalar, 1 lane) here, SSE4.1, AVX2 and AVX-512 in their
//! own modules. Only the lane implementations and the dispatch hold `unsafe` intrinsics.

#[cfg(target_arch = "x86_64")]
pub mod avx2;
#[cfg(target_arch = "x86_64")]
pub mod avx512;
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
    /// Loads `WIDTH` bytes as floats `0.0..=255.0` (no alignment required).
    unsafe fn load_u8(p: *const u8) -> Self;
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

/// Name of the kernel set in use: "avx512", "avx2", "sse4.1" or "scalar". When `KDRAY_ISA`
/// forces a width this CPU lacks (or an unknown one), scenes refuse to build and this says
/// "scalar".
pub fn isa_name() -> &'static str {
    dispatch::isa_or_scalar().name()
}
