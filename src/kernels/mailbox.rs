//! Inverse mailboxing (section 6 of `docs/math.md`): per packet, the ids of the last 8 triangles
//! tested, in a ring that lives in the traversal's stack frame. Thread-safe by construction and
//! no memory per triangle; the check is one 8-wide (two 4-wide, half a 16-wide) integer compare.

use super::Lanes;

/// Slots that never match a triangle: indices stay below `2^31 - 1`.
const EMPTY: u32 = u32::MAX;

/// The ring as id vectors of the kernel's width (`ceil(8 / WIDTH)` of them: one for AVX2 and
/// AVX-512, two for SSE, eight scalars), so that recording an id is a blend into a register and
/// the next check reads no memory just written by a narrower store (a store-forwarding stall on
/// every triangle, with the ring in an array).
#[derive(Clone, Copy)]
pub struct Mailbox<L: Lanes> {
    ring: [L::Ids; 8],
    /// Lanes (bit i = lane i) each slot's triangle has been tested against.
    lanes: [u32; 8],
    next: usize,
}

impl<L: Lanes> Mailbox<L> {
    pub const SLOTS: usize = 8;
    const VECTORS: usize = Self::SLOTS.div_ceil(L::WIDTH);

    /// An empty ring.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    #[inline(always)]
    pub unsafe fn new() -> Mailbox<L> {
        Mailbox {
            // SAFETY: under the caller's ISA contract.
            ring: [unsafe { L::ids_splat(EMPTY) }; 8],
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
    pub unsafe fn untested(&mut self, id: u32, live: u32) -> u32 {
        // SAFETY: lane operations under the caller's ISA contract.
        unsafe {
            let key = L::ids_splat(id);
            for k in 0..Self::VECTORS {
                let bits = L::mask_bits(L::ids_eq(self.ring[k], key));
                if bits != 0 {
                    let s = k * L::WIDTH + bits.trailing_zeros() as usize;
                    let new = live & !self.lanes[s];
                    self.lanes[s] |= live;
                    return new;
                }
            }
            let (k, lane) = (self.next / L::WIDTH, self.next % L::WIDTH);
            self.ring[k] = L::ids_select(L::mask_from_bits(1 << lane), key, self.ring[k]);
            self.lanes[self.next] = live;
            self.next = (self.next + 1) % Self::SLOTS;
            live
        }
    }
}
