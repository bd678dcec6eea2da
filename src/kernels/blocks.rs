//! A scene's records in blocks of [`Primitive::LEAF_BLOCK`] (`W`): within a block, word `j` of its
//! `W` records lies in `W` consecutive words, then word `j + 1`, and so on (an array of
//! structures of arrays). One vector load then puts one field of a block's records in lanes, as
//! the single-ray leaf test of several records at once reads them, without gathering each lane
//! from its own record; a packet's test of one record broadcasts each of its fields from its own
//! word, as from an array of records. With `W = 1` this is an array of records.
//!
//! A run of records the single-ray leaf test reads in lanes starts a block ([`Blocks::lanes`]);
//! the wide BVH aligns its leaves so.

use super::{Lanes, Primitive};
use crate::error::{Result, try_vec};
use std::marker::PhantomData;
use std::mem::{MaybeUninit, size_of};

/// Four words, aligned so that a four-lane load of one field of a block never splits a line.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
struct Quad([u32; 4]);

/// The records of type `P`, numbered `0..len`, in blocks of `P::LEAF_BLOCK`.
#[derive(Debug)]
pub struct Blocks<P> {
    words: Vec<Quad>,
    len: usize,
    record: PhantomData<P>,
}

impl<P: Primitive> Blocks<P> {
    /// Words per record. A [`Primitive`] is made of 4-byte words without padding.
    const WORDS: usize = {
        assert!(size_of::<P>().is_multiple_of(4) && size_of::<P>() > 0);
        size_of::<P>() / 4
    };
    /// Records per block.
    const W: usize = {
        assert!(P::LEAF_BLOCK.is_power_of_two() && P::LEAF_BLOCK <= 16);
        P::LEAF_BLOCK
    };

    /// Room for `records` records, none yet; `what` names them in an out-of-memory error.
    pub fn with_capacity(records: usize, what: &str) -> Result<Blocks<P>> {
        let blocks = records.div_ceil(Self::W);
        let quads = (blocks * Self::W * Self::WORDS).div_ceil(4);
        let mut words = try_vec::<Quad>(quads, what)?;
        words.resize(quads, Quad([0; 4]));
        Ok(Blocks {
            words,
            len: 0,
            record: PhantomData,
        })
    }

    /// `records` in blocks.
    pub fn from_records(records: &[P]) -> Result<Blocks<P>> {
        let mut b = Blocks::with_capacity(records.len(), "triangle records")?;
        for &r in records {
            b.push(r);
        }
        Ok(b)
    }

    /// Records held (in blocks that may have room for more: their last lanes hold
    /// [`Primitive::filler`]s).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes on the heap, the blocks' unused lanes included.
    pub fn bytes(&self) -> usize {
        self.words.capacity() * size_of::<Quad>()
    }

    /// Record `r` after the records held. Panics past the room made for them.
    pub fn push(&mut self, rec: P) {
        let r = self.len;
        assert!(
            Self::last_word(r) < 4 * self.words.len(),
            "no room for record {r}"
        );
        if r.is_multiple_of(Self::W) {
            // A new block: its lanes after this record hold filler until records take them, so
            // that the leaf test may take any block whole.
            for k in r + 1..r + Self::W {
                // SAFETY: within the block of record `r`, for which `with_capacity` made room.
                unsafe { write::<P>(&mut self.words, k, rec.filler()) }
            }
        }
        self.len += 1;
        self.set(r, rec);
    }

    /// Record `r`, copied out of its block. Panics for `r >= len`.
    #[inline(always)]
    pub fn get(&self, r: usize) -> P {
        assert!(r < self.len);
        // SAFETY: record `r < len` has its words within `words` (`with_capacity` made room for
        // every record `push` took).
        unsafe { read::<P>(&self.words, r) }
    }

    /// Replaces record `r`. Panics for `r >= len`.
    pub fn set(&mut self, r: usize, rec: P) {
        assert!(r < self.len);
        // SAFETY: as `get`.
        unsafe { write::<P>(&mut self.words, r, rec) }
    }

    /// The records in order.
    pub fn iter(&self) -> impl Iterator<Item = P> + '_ {
        (0..self.len).map(|r| self.get(r))
    }

    /// A copy (an error when out of memory).
    pub fn try_clone(&self) -> Result<Blocks<P>> {
        Ok(Blocks {
            words: crate::error::try_copy(&self.words, "triangle records")?,
            len: self.len,
            record: PhantomData,
        })
    }

    /// Each record `r` replaced by `f(r, record, &mut side[r])`, in parallel over runs of `chunk`
    /// records (a multiple of the block size); `None` as soon as one `f` is, else the sum of the
    /// `f`s' counts. The records are then changed in part. `side` holds a value per record (`()`
    /// for none).
    pub fn par_update<T: Send>(
        &mut self,
        chunk: usize,
        side: &mut [T],
        f: impl Fn(usize, &mut P, &mut T) -> Option<u64> + Sync,
    ) -> Option<u64> {
        use rayon::prelude::*;
        assert!(
            chunk.is_multiple_of(Self::W) && (chunk * Self::WORDS).is_multiple_of(4) && chunk > 0
        );
        assert_eq!(side.len(), self.len);
        let quads = chunk * Self::WORDS / 4;
        self.words
            .par_chunks_mut(quads)
            .zip(side.par_chunks_mut(chunk))
            .enumerate()
            .map(|(c, (words, side))| {
                let first = c * chunk;
                let mut sum = 0;
                for (local, t) in side.iter_mut().enumerate() {
                    // SAFETY: the chunk holds whole blocks, records `first..first + chunk`, of
                    // which `side` names those held.
                    let mut rec = unsafe { read::<P>(words, local) };
                    sum += f(first + local, &mut rec, t)?;
                    // SAFETY: as the read.
                    unsafe { write::<P>(words, local, rec) };
                }
                Some(sum)
            })
            .try_reduce(|| 0, |a, b| Some(a + b))
    }

    /// The addresses from the first word of the blocks of `records` to past their last (for a
    /// prefetch: computed without a check, nothing read).
    #[inline(always)]
    pub fn span(&self, records: std::ops::Range<usize>) -> (usize, usize) {
        let base = self.words.as_ptr() as usize;
        let block = Self::W * Self::WORDS * 4;
        let start = base.wrapping_add(records.start / Self::W * block);
        let end = base.wrapping_add(records.end.div_ceil(Self::W) * block);
        (start, end)
    }

    /// Where word `j` of record `r` is, in words from the first.
    #[inline(always)]
    fn word(r: usize, j: usize) -> usize {
        (r / Self::W) * (Self::W * Self::WORDS) + j * Self::W + r % Self::W
    }

    /// The last word of record `r`.
    fn last_word(r: usize) -> usize {
        Self::word(r, Self::WORDS - 1)
    }

    /// Word `j` of records `first..first + L::WIDTH` in lanes: a field of a run of records in
    /// one load. `first` starts a block, or (in lanes narrower than the block) lies in one at a
    /// multiple of `L::WIDTH`, so the lanes are one block's; lanes past the records held read
    /// the block's filler ([`Primitive::filler`]).
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]); `first < len`,
    /// `first.is_multiple_of(L::WIDTH)` and `L::WIDTH <= W`.
    #[inline(always)]
    pub unsafe fn lanes<L: Lanes>(&self, first: usize, j: usize) -> L {
        debug_assert!(first < self.len && first.is_multiple_of(L::WIDTH) && L::WIDTH <= Self::W);
        debug_assert!(j < Self::WORDS);
        // SAFETY: the caller's contract; told to the compiler, the offset of `first` within its
        // block is known to be a whole run of lanes, and is not computed.
        unsafe { std::hint::assert_unchecked(first.is_multiple_of(L::WIDTH)) };
        // SAFETY: the block of `first` lies within `words` (`first < len`), and the lanes from
        // `first` to the end of its `L::WIDTH`-aligned run stay in it (the caller's contract);
        // under the caller's ISA contract.
        unsafe { L::load(self.words.as_ptr().cast::<f32>().add(Self::word(first, j))) }
    }
}

/// Record `r` of the words of whole blocks `words` (a [`Blocks`]' or a run of its blocks').
///
/// # Safety
/// The words of record `r` lie within `words`, written from a `P`.
#[inline(always)]
unsafe fn read<P: Primitive>(words: &[Quad], r: usize) -> P {
    debug_assert!(Blocks::<P>::last_word(r) < 4 * words.len());
    let mut rec = MaybeUninit::<P>::uninit();
    let out = rec.as_mut_ptr().cast::<u32>();
    let w = words.as_ptr().cast::<u32>();
    // SAFETY: the words are within `words` (the caller's contract); `P` is 4-byte words
    // without padding (`Primitive`'s contract), every one of them written here.
    unsafe {
        for j in 0..Blocks::<P>::WORDS {
            out.add(j).write(*w.add(Blocks::<P>::word(r, j)));
        }
        rec.assume_init()
    }
}

/// Replaces record `r` of the words of whole blocks `words`.
///
/// # Safety
/// The words of record `r` lie within `words`.
#[inline(always)]
unsafe fn write<P: Primitive>(words: &mut [Quad], r: usize, rec: P) {
    debug_assert!(Blocks::<P>::last_word(r) < 4 * words.len());
    let from = (&rec as *const P).cast::<u32>();
    let w = words.as_mut_ptr().cast::<u32>();
    // SAFETY: the words are within `words` (the caller's contract); `P` is plain words.
    unsafe {
        for j in 0..Blocks::<P>::WORDS {
            *w.add(Blocks::<P>::word(r, j)) = *from.add(j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{TriAccel, TriVerts};
    use crate::test_rng::TestRng;
    use glam::Vec3;

    fn records<P: Primitive>(n: usize, rng: &mut TestRng) -> Vec<P> {
        (0..n)
            .map(|i| {
                loop {
                    let mut v = || Vec3::new(rng.signed(), rng.signed(), rng.signed());
                    if let Some(r) = P::new([v(), v(), v()], i as u32, 7) {
                        break r;
                    }
                }
            })
            .collect()
    }

    /// Every record reads back as it was put in, after `set` and `par_update` too, for a block of
    /// four (TriAccel) and of one (TriVerts, 44 bytes: the array rounded up to 16).
    fn round_trip<P: Primitive + PartialEq>(w: usize) {
        let mut rng = TestRng::new(5);
        for n in [0, 1, 3, 4, 5, 4097, 9000] {
            let recs = records::<P>(n, &mut rng);
            let mut b = Blocks::from_records(&recs).unwrap();
            assert_eq!(b.len(), n);
            assert!(b.iter().eq(recs.iter().copied()));
            assert_eq!(
                b.bytes(),
                (n.div_ceil(w) * w * size_of::<P>()).next_multiple_of(16)
            );
            if n > 2 {
                b.set(2, recs[0]);
                assert!(b.get(2) == recs[0] && b.get(1) == recs[1] && b.get(3 % n) == recs[3 % n]);
                b.set(2, recs[2]);
            }
            let other = records::<P>(n, &mut rng);
            let mut side = vec![0usize; n];
            let sum = b.par_update(4096, &mut side, |r, rec, t| {
                assert!(*rec == recs[r]);
                *rec = other[r];
                *t = r;
                Some(r as u64)
            });
            assert!(side.iter().enumerate().all(|(r, &t)| t == r));
            assert_eq!(sum, Some((0..n as u64).sum()));
            assert!(b.iter().eq(other.iter().copied()));
            assert!(b.try_clone().unwrap().iter().eq(other.iter().copied()));
        }
    }

    #[test]
    fn records_read_back_as_they_were_stored() {
        round_trip::<TriAccel>(4);
        round_trip::<TriVerts>(1);
    }

    /// A field of a block's records in four lanes is that field of each record, in order, and
    /// filler after the records.
    #[test]
    fn a_field_of_a_block_loads_in_lanes() {
        let mut rng = TestRng::new(9);
        let recs = records::<TriAccel>(11, &mut rng);
        let b = Blocks::from_records(&recs).unwrap();
        for first in (0..recs.len()).step_by(4) {
            for lane in 0..4.min(recs.len() - first) {
                // SAFETY: the scalar lanes need no particular CPU; `first + lane` is held.
                let nu = unsafe { b.lanes::<f32>(first + lane, 0) };
                let ci = unsafe { b.lanes::<f32>(first + lane, 9) }.to_bits();
                assert_eq!(nu.to_bits(), recs[first + lane].nu.to_bits());
                assert_eq!(ci, recs[first + lane].ci);
            }
            #[cfg(target_arch = "x86_64")]
            {
                use std::arch::x86_64::*;
                let mut out = [0f32; 4];
                // SAFETY: SSE2 is part of x86_64; `first` starts a block.
                unsafe { b.lanes::<__m128>(first, 5).store(out.as_mut_ptr()) };
                for (k, &x) in out.iter().enumerate().take(recs.len() - first) {
                    assert_eq!(x.to_bits(), recs[first + k].e0u.to_bits());
                }
            }
        }
        // Past the records, the last block's lanes hold filler (its first record's, `push`).
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::*;
            let mut nu = [0f32; 4];
            // SAFETY: SSE2 is part of x86_64; record 8 starts the last block.
            unsafe { b.lanes::<__m128>(8, 0).store(nu.as_mut_ptr()) };
            assert_eq!(nu[3].to_bits(), recs[8].filler().nu.to_bits());
            assert!(nu[3].is_nan());
        }
        let (start, end) = b.span(4..9);
        assert_eq!(end - start, 2 * 4 * size_of::<TriAccel>());
    }
}
