//! AVX2: `__m256`, 8 lanes; a 16-ray packet is two register groups. Masks are all-ones/all-zeros
//! float lanes. No FMA, on purpose: fused rounding would make the lanes differ from the scalar
//! kernel, and single rays, packets and streams must report the same t, u, v.

use super::Lanes;
use std::arch::x86_64::*;

// SAFETY: every method is an AVX/AVX2 intrinsic; the trait's contract makes callers run them
// only inside code compiled with the AVX2 set's features (`dispatch::simd_isas`: AVX2
// among them) on a CPU that has them.
unsafe impl Lanes for __m256 {
    const WIDTH: usize = 8;
    type Mask = __m256;
    type Ids = __m256i;

    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: the caller passes 8 readable floats.
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: the caller passes 8 writable floats.
        unsafe { _mm256_storeu_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_add_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_sub_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_mul_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn div(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_div_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn le(self, o: Self) -> Self::Mask {
        // SAFETY: AVX under the trait's contract; ordered, non-signalling.
        unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn lt(self, o: Self) -> Self::Mask {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn eq(self, o: Self) -> Self::Mask {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_cmp_ps::<_CMP_EQ_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn nonzero(self) -> Self::Mask {
        // SAFETY: AVX under the trait's contract; NEQ_OQ is false on NaN.
        unsafe { _mm256_cmp_ps::<_CMP_NEQ_OQ>(self, _mm256_setzero_ps()) }
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), self) }
    }
    #[inline(always)]
    unsafe fn sign(self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_and_ps(self, _mm256_set1_ps(-0.0)) }
    }
    #[inline(always)]
    unsafe fn xor(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_xor_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn and(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_and_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn signs_agree(a: Self, b: Self, c: Self, s: Self) -> Self::Mask {
        // SAFETY: AVX2 under the trait's contract.
        unsafe {
            let x = _mm256_or_ps(
                _mm256_or_ps(_mm256_xor_ps(a, s), _mm256_xor_ps(b, s)),
                _mm256_xor_ps(c, s),
            );
            // Sign bit clear <=> the integer is > -1.
            _mm256_castsi256_ps(_mm256_cmpgt_epi32(
                _mm256_castps_si256(x),
                _mm256_set1_epi32(-1),
            ))
        }
    }
    #[inline(always)]
    unsafe fn select(m: Self::Mask, a: Self, b: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_blendv_ps(b, a, m) }
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_min_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_max_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mask_and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_and_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mask_andnot(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        // SAFETY: AVX under the trait's contract (andnot negates its first operand).
        unsafe { _mm256_andnot_ps(b, a) }
    }
    #[inline(always)]
    unsafe fn sign_bits(self) -> u32 {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_movemask_ps(self) as u32 }
    }
    #[inline(always)]
    unsafe fn mask_bits(m: Self::Mask) -> u32 {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_movemask_ps(m) as u32 }
    }
    #[inline(always)]
    unsafe fn mask_from_bits(bits: u32) -> Self::Mask {
        // SAFETY: AVX2 under the trait's contract.
        unsafe {
            let lane_bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            let b = _mm256_and_si256(_mm256_set1_epi32(bits as i32), lane_bit);
            _mm256_castsi256_ps(_mm256_cmpeq_epi32(b, lane_bit))
        }
    }
    #[inline(always)]
    unsafe fn ids_splat(x: u32) -> Self::Ids {
        // SAFETY: AVX under the trait's contract.
        unsafe { _mm256_set1_epi32(x as i32) }
    }
    #[inline(always)]
    unsafe fn ids_load(p: *const u32) -> Self::Ids {
        // SAFETY: the caller passes 8 readable ids.
        unsafe { _mm256_loadu_si256(p as *const __m256i) }
    }
    #[inline(always)]
    unsafe fn ids_store(v: Self::Ids, p: *mut u32) {
        // SAFETY: the caller passes 8 writable ids.
        unsafe { _mm256_storeu_si256(p as *mut __m256i, v) }
    }
    #[inline(always)]
    unsafe fn ids_lt(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: AVX2 under the trait's contract.
        unsafe { _mm256_castsi256_ps(_mm256_cmpgt_epi32(b, a)) }
    }
    #[inline(always)]
    unsafe fn ids_eq(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: AVX2 under the trait's contract.
        unsafe { _mm256_castsi256_ps(_mm256_cmpeq_epi32(a, b)) }
    }
    #[inline(always)]
    unsafe fn ids_select(m: Self::Mask, a: Self::Ids, b: Self::Ids) -> Self::Ids {
        // SAFETY: AVX under the trait's contract.
        unsafe {
            _mm256_castps_si256(_mm256_blendv_ps(
                _mm256_castsi256_ps(b),
                _mm256_castsi256_ps(a),
                m,
            ))
        }
    }
}
