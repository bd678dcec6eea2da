//! Inverse mailboxing (section 4 of `NOTES.md`): per packet, the ids of the last 8 triangles
//! tested, in a ring that lives in the traversal's stack frame. Thread-safe by construction and
//! no memory per triangle; the check is one 8-wide (two 4-wide, half a 16-wide) integer compare.

use super::Lanes;

/// Slots that never match a triangle: indices stay below `2^31 - 1`.
const EMPTY: u32 = u32::MAX;

/// The ring, padded to 16 slots so that every width can load whole vectors from it; only the
/// first 8 are ever filled.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub struct Mailbox {
    ring: [u32; 16],
    /// Lanes (bit i = lane i) each slot's triangle has been tested against.
    lanes: [u32; 8],
    next: usize,
}

impl Default for Mailbox {
    fn default() -> Self {
        Mailbox::new()
    }
}

impl Mailbox {
    pub const SLOTS: usize = 8;

    #[inline(always)]
    pub fn new() -> Mailbox {
        Mailbox {
            ring: [EMPTY; 16],
            lanes: [0; 8],
            next: 0,
        }
    }

    /// The lanes of `live` that have not been tested against triangle `id` yet, recording them
    /// as tested: all of `live` for a triangle not among the last 8, none when every live lane
    /// met it in an earlier leaf. Lanes are tested only in leaves their interval reaches, as a
    /// single ray is, so a lane live here may not have been live where the triangle was last seen.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    #[inline(always)]
    pub unsafe fn untested<L: Lanes>(&mut self, id: u32, live: u32) -> u32 {
        // SAFETY: lane operations under the caller's ISA contract; each load reads
        // `L::WIDTH <= 16` slots starting at `k * L::WIDTH < 8`, inside the 16-slot ring.
        let slot = unsafe {
            let key = L::ids_splat(id);
            let mut found = None;
            let mut k = 0;
            while k < Self::SLOTS {
                let slots = L::ids_load(self.ring.as_ptr().add(k));
                let bits = L::mask_bits(L::ids_eq(slots, key));
                if bits != 0 {
                    found = Some(k + bits.trailing_zeros() as usize);
                    break;
                }
                k += L::WIDTH;
            }
            found
        };
        match slot {
            Some(s) => {
                let new = live & !self.lanes[s];
                self.lanes[s] |= live;
                new
            }
            None => {
                self.ring[self.next] = id;
                self.lanes[self.next] = live;
                self.next = (self.next + 1) % Self::SLOTS;
                live
            }
        }
    }
}
