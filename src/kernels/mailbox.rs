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
            next: 0,
        }
    }

    /// Whether `id` is among the last 8 recorded; if not, records it (evicting the oldest).
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    #[inline(always)]
    pub unsafe fn seen_or_insert<L: Lanes>(&mut self, id: u32) -> bool {
        // SAFETY: lane operations under the caller's ISA contract; each load reads
        // `L::WIDTH <= 16` slots starting at `k * L::WIDTH < 8`, inside the 16-slot ring.
        let seen = unsafe {
            let key = L::ids_splat(id);
            let mut bits = 0;
            let mut k = 0;
            while k < Self::SLOTS {
                let slots = L::ids_load(self.ring.as_ptr().add(k));
                bits |= L::mask_bits(L::ids_eq(slots, key));
                k += L::WIDTH;
            }
            bits != 0
        };
        if !seen {
            self.ring[self.next] = id;
            self.next = (self.next + 1) % Self::SLOTS;
        }
        seen
    }
}
