//! AVX-512F: `__m512`, 16 lanes; a whole 16-ray packet in one register group, one kernel call
//! per triangle. Masks are `__mmask16` bit masks, so movemask and blends cost nothing extra.
//! No FMA in the hit tests, on purpose (see `avx2.rs`).

use super::Lanes;
use std::arch::x86_64::*;

// SAFETY: every method is an AVX-512F intrinsic; the trait's contract makes callers run them
// only inside `#[target_feature(enable = "avx512f")]` code on a CPU that has it.
unsafe impl Lanes for __m512 {
    const WIDTH: usize = 16;
    type Mask = __mmask16;
    type Ids = __m512i;

    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: the caller passes 16 readable floats.
        unsafe { _mm512_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: the caller passes 16 writable floats.
        unsafe { _mm512_storeu_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_add_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_sub_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_mul_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn div(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_div_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn le(self, o: Self) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract; ordered.
        unsafe { _mm512_cmp_ps_mask::<_CMP_LE_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn lt(self, o: Self) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn eq(self, o: Self) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(self, o) }
    }
    #[inline(always)]
    unsafe fn nonzero(self) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract; NEQ_OQ is false on NaN.
        unsafe { _mm512_cmp_ps_mask::<_CMP_NEQ_OQ>(self, _mm512_setzero_ps()) }
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_abs_ps(self) }
    }
    #[inline(always)]
    unsafe fn sign(self) -> Self {
        // SAFETY: AVX-512F under the trait's contract (integer logic: the float forms are
        // AVX-512DQ).
        unsafe {
            let s = _mm512_and_si512(_mm512_castps_si512(self), _mm512_set1_epi32(i32::MIN));
            _mm512_castsi512_ps(s)
        }
    }
    #[inline(always)]
    unsafe fn xor(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract (integer logic, as above).
        unsafe {
            _mm512_castsi512_ps(_mm512_xor_si512(
                _mm512_castps_si512(self),
                _mm512_castps_si512(o),
            ))
        }
    }
    #[inline(always)]
    unsafe fn and(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract (integer logic, as above).
        unsafe {
            _mm512_castsi512_ps(_mm512_and_si512(
                _mm512_castps_si512(self),
                _mm512_castps_si512(o),
            ))
        }
    }
    #[inline(always)]
    unsafe fn signs_agree(a: Self, b: Self, c: Self, s: Self) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract (integer logic: the float forms are
        // AVX-512DQ).
        unsafe {
            let (a, b, c, s) = (
                _mm512_castps_si512(a),
                _mm512_castps_si512(b),
                _mm512_castps_si512(c),
                _mm512_castps_si512(s),
            );
            let x = _mm512_or_si512(
                _mm512_or_si512(_mm512_xor_si512(a, s), _mm512_xor_si512(b, s)),
                _mm512_xor_si512(c, s),
            );
            // Sign bit clear <=> the integer is > -1.
            _mm512_cmpgt_epi32_mask(x, _mm512_set1_epi32(-1))
        }
    }
    #[inline(always)]
    unsafe fn select(m: Self::Mask, a: Self, b: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_mask_blend_ps(m, b, a) }
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_min_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_max_ps(self, o) }
    }
    #[inline(always)]
    unsafe fn mask_and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        a & b
    }
    #[inline(always)]
    unsafe fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        a | b
    }
    #[inline(always)]
    unsafe fn mask_andnot(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        a & !b
    }
    #[inline(always)]
    unsafe fn sign_bits(self) -> u32 {
        // SAFETY: AVX-512F under the trait's contract: a set sign bit is a negative integer.
        unsafe { _mm512_cmplt_epi32_mask(_mm512_castps_si512(self), _mm512_setzero_si512()) as u32 }
    }
    #[inline(always)]
    unsafe fn mask_bits(m: Self::Mask) -> u32 {
        m as u32
    }
    #[inline(always)]
    unsafe fn mask_from_bits(bits: u32) -> Self::Mask {
        bits as u16
    }
    #[inline(always)]
    unsafe fn ids_splat(x: u32) -> Self::Ids {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_set1_epi32(x as i32) }
    }
    #[inline(always)]
    unsafe fn ids_load(p: *const u32) -> Self::Ids {
        // SAFETY: the caller passes 16 readable ids.
        unsafe { _mm512_loadu_si512(p as *const __m512i) }
    }
    #[inline(always)]
    unsafe fn ids_store(v: Self::Ids, p: *mut u32) {
        // SAFETY: the caller passes 16 writable ids.
        unsafe { _mm512_storeu_si512(p as *mut __m512i, v) }
    }
    #[inline(always)]
    unsafe fn ids_lt(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_cmplt_epi32_mask(a, b) }
    }
    #[inline(always)]
    unsafe fn ids_eq(a: Self::Ids, b: Self::Ids) -> Self::Mask {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_cmpeq_epi32_mask(a, b) }
    }
    #[inline(always)]
    unsafe fn ids_select(m: Self::Mask, a: Self::Ids, b: Self::Ids) -> Self::Ids {
        // SAFETY: AVX-512F under the trait's contract.
        unsafe { _mm512_mask_blend_epi32(m, b, a) }
    }
}
