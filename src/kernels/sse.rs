//! SSE4.1: `__m128`, 4 lanes; a 16-ray packet is four register groups, the paper's four kernel
//! calls per triangle. Masks are all-ones/all-zeros float lanes, as the compares produce them.

use super::Lanes;
use std::arch::x86_64::*;

// SAFETY: every method is an SSE/SSE2/SSE4.1 intrinsic; the trait's contract makes callers run
// them only inside `#[target_feature(enable = "sse4.1")]` code on a CPU that has it.
unsafe impl Lanes for __m128 {
    const WIDTH: usize = 4;
    type Mask = __m128;
    type Ids = __m128i;

    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        // SAFETY: SSE is available under the trait's contract.
        unsafe { _mm_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: the caller passes 4 readable floats.
        unsafe { _mm_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: the caller passes 4 writable floats.
        unsafe { _mm_storeu_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_add_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_sub_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_mul_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn div(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_div_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn le(self, o: Self) -> Self::Mask {
        // SAFETY: SSE under the trait's contract; cmple is ordered (false on NaN).
        unsafe { _mm_cmple_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn lt(self, o: Self) -> Self::Mask {
        // SAFETY: SSE under the trait's contract; cmplt is ordered.
        unsafe { _mm_cmplt_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn eq(self, o: Self) -> Self::Mask {
        // SAFETY: SSE under the trait's contract; cmpeq is ordered.
        unsafe { _mm_cmpeq_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn nonzero(self) -> Self::Mask {
        // SAFETY: SSE under the trait's contract. cmpneq is unordered (true on NaN), hence
        // the two ordered compares.
        unsafe {
            let z = _mm_setzero_ps();
            _mm_or_ps(_mm_cmplt_ps(self, z), _mm_cmpgt_ps(self, z))
        }
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_andnot_ps(_mm_set1_ps(-0.0), self) }
    }
    #[inline(always)]
    unsafe fn sign(self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_and_ps(self, _mm_set1_ps(-0.0)) }
    }
    #[inline(always)]
    unsafe fn xor(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_xor_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn and(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_and_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn signs_agree(a: Self, b: Self, c: Self, s: Self) -> Self::Mask {
        // SAFETY: SSE2 under the trait's contract.
        unsafe {
            let x = _mm_or_ps(
                _mm_or_ps(_mm_xor_ps(a, s), _mm_xor_ps(b, s)),
                _mm_xor_ps(c, s),
            );
            // Sign bit clear <=> the integer is > -1.
            _mm_castsi128_ps(_mm_cmpgt_epi32(_mm_castps_si128(x), _mm_set1_epi32(-1)))
        }
    }
    #[inline(always)]
    unsafe fn select(m: Self::Mask, a: Self, b: Self) -> Self {
        // SAFETY: SSE4.1 under the trait's contract.
        unsafe { _mm_blendv_ps(b, a, m) }
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_min_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_max_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mask_and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_and_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mask_andnot(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: SSE under the trait's contract (andnot negates its first operand).
        unsafe { _mm_andnot_ps(b, a) }
    }
    #[inline(always)]
    unsafe fn sign_bits(self) -> u32 {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_movemask_ps(self) as u32 }
    }
    #[inline(always)]
    unsafe fn mask_bits(m: Self::Mask) -> u32 {
        // SAFETY: SSE under the trait's contract.
        unsafe { _mm_movemask_ps(m) as u32 }
    }
    #[inline(always)]
    unsafe fn mask_from_bits(bits: u32) -> Self::Mask {
        // SAFETY: SSE2 under the trait's contract.
        unsafe {
            let lane_bit = _mm_setr_epi32(1, 2, 4, 8);
            let b = _mm_and_si128(_mm_set1_epi32(bits as i32), lane_bit);
            _mm_castsi128_ps(_mm_cmpeq_epi32(b, lane_bit))
        }
    }
    #[inline(always)]
    unsafe fn ids_splat(x: u32) -> Self::Ids {
        // SAFETY: SSE2 under the trait's contract.
        unsafe { _mm_set1_epi32(x as i32) }
    }
    #[inline(always)]
    unsafe fn ids_load(p: *const u32) -> Self::Ids {
        // SAFETY: the caller passes 4 readable ids.
        unsafe { _mm_loadu_si128(p as *const __m128i) }
    }
    #[inline(always)]
    unsafe fn ids_store(v: Self::Ids, p: *mut u32) {
        // SAFETY: the caller passes 4 writable ids.
        unsafe { _mm_storeu_si128(p as *mut __m128i, v) }
    }
    #[inline(always)]
    unsafe fn ids_lt(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: SSE2 under the trait's contract.
        unsafe { _mm_castsi128_ps(_mm_cmplt_epi32(a, b)) }
    }
    #[inline(always)]
    unsafe fn ids_eq(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: SSE2 under the trait's contract.
        unsafe { _mm_castsi128_ps(_mm_cmpeq_epi32(a, b)) }
    }
    #[inline(always)]
    unsafe fn ids_select(m: Self::Mask, a: Self::Ids, b: Self::Ids) -> Self::Ids {
        // SAFETY: SSE4.1 under the trait's contract.
        unsafe { _mm_castps_si128(_mm_blendv_ps(_mm_castsi128_ps(b), _mm_castsi128_ps(a), m)) }
    }
}
