//! The 1-lane instantiation: plain `f32`, used for single rays and as the portable fallback.

use super::Lanes;

// SAFETY: plain scalar arithmetic; nothing here depends on the CPU.
unsafe impl Lanes for f32 {
    const WIDTH: usize = 1;
    type Mask = bool;
    type Ids = u32;

    #[inline(always)]
    unsafe fn splat(x: f32) -> f32 {
        x
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> f32 {
        // SAFETY: the caller passes a readable pointer.
        unsafe { p.read_unaligned() }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: the caller passes a writable pointer.
        unsafe { p.write_unaligned(self) }
    }
    #[inline(always)]
    unsafe fn add(self, o: f32) -> f32 {
        self + o
    }
    #[inline(always)]
    unsafe fn sub(self, o: f32) -> f32 {
        self - o
    }
    #[inline(always)]
    unsafe fn mul(self, o: f32) -> f32 {
        self * o
    }
    #[inline(always)]
    unsafe fn div(self, o: f32) -> f32 {
        self / o
    }
    #[inline(always)]
    unsafe fn le(self, o: f32) -> bool {
        self <= o
    }
    #[inline(always)]
    unsafe fn lt(self, o: f32) -> bool {
        self < o
    }
    #[inline(always)]
    unsafe fn eq(self, o: f32) -> bool {
        self == o
    }
    // `self != 0.0` would be true on NaN.
    #[allow(clippy::double_comparisons)]
    #[inline(always)]
    unsafe fn nonzero(self) -> bool {
        self.abs() > 0.0
    }
    #[inline(always)]
    unsafe fn abs(self) -> f32 {
        f32::abs(self)
    }
    #[inline(always)]
    unsafe fn sign(self) -> f32 {
        f32::from_bits(self.to_bits() & 0x8000_0000)
    }
    #[inline(always)]
    unsafe fn xor(self, o: f32) -> f32 {
        f32::from_bits(self.to_bits() ^ o.to_bits())
    }
    #[inline(always)]
    unsafe fn and(self, o: f32) -> f32 {
        f32::from_bits(self.to_bits() & o.to_bits())
    }
    #[inline(always)]
    unsafe fn signs_agree(a: f32, b: f32, c: f32, s: f32) -> bool {
        let (a, b, c, s) = (a.to_bits(), b.to_bits(), c.to_bits(), s.to_bits());
        ((a ^ s) | (b ^ s) | (c ^ s)) >> 31 == 0
    }
    #[inline(always)]
    unsafe fn select(m: bool, a: f32, b: f32) -> f32 {
        if m { a } else { b }
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        if self < o { self } else { o }
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        if self > o { self } else { o }
    }
    #[inline(always)]
    unsafe fn mask_and(a: bool, b: bool) -> bool {
        a & b
    }
    #[inline(always)]
    unsafe fn mask_or(a: bool, b: bool) -> bool {
        a | b
    }
    #[inline(always)]
    unsafe fn mask_andnot(a: bool, b: bool) -> bool {
        a & !b
    }
    #[inline(always)]
    unsafe fn sign_bits(self) -> u32 {
        self.to_bits() >> 31
    }
    #[inline(always)]
    unsafe fn mask_bits(m: bool) -> u32 {
        m as u32
    }
    #[inline(always)]
    unsafe fn mask_from_bits(bits: u32) -> bool {
        bits & 1 != 0
    }
    #[inline(always)]
    unsafe fn ids_splat(x: u32) -> u32 {
        x
    }
    #[inline(always)]
    unsafe fn ids_load(p: *const u32) -> u32 {
        // SAFETY: the caller passes a readable pointer.
        unsafe { p.read_unaligned() }
    }
    #[inline(always)]
    unsafe fn ids_store(v: u32, p: *mut u32) {
        // SAFETY: the caller passes a writable pointer.
        unsafe { p.write_unaligned(v) }
    }
    #[inline(always)]
    unsafe fn ids_lt(a: u32, b: u32) -> bool {
        (a as i32) < (b as i32)
    }
    #[inline(always)]
    unsafe fn ids_eq(a: u32, b: u32) -> bool {
        a == b
    }
    #[inline(always)]
    unsafe fn ids_select(m: bool, a: u32, b: u32) -> u32 {
        if m { a } else { b }
    }
}
