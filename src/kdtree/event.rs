//! Split events of the Wald-Havran build, packed into one `u64` each so that sorting by the
//! integer sorts by (position, kind, triangle) — the order the SAH sweep needs, and a total order,
//! so every sort is deterministic whatever the thread count.
//!
//! ```text
//! bits 32-63 : position, as an order-preserving u32 image of the f32
//! bits 30-31 : kind: 0 = end, 1 = planar, 2 = start (ends before planars before starts at one
//!              position, as the sweep requires)
//! bits  0-29 : the triangle's index local to the node (its rank in the node's triangle list)
//! ```

pub(super) const END: u64 = 0;
pub(super) const PLANAR: u64 = 1;
pub(super) const START: u64 = 2;

const IDX_MASK: u64 = (1 << 30) - 1;

/// Triangles a node may hold: local indices have 30 bits.
pub(super) const MAX_TRIANGLES: usize = 1 << 30;

#[inline(always)]
pub(super) fn sortable(f: f32) -> u32 {
    // `+ 0.0` turns -0 into +0: the two must be one split position.
    let b = (f + 0.0).to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

#[inline(always)]
fn unsortable(s: u32) -> f32 {
    f32::from_bits(if s & 0x8000_0000 != 0 {
        s & 0x7FFF_FFFF
    } else {
        !s
    })
}

#[inline(always)]
pub(super) fn make(pos: f32, kind: u64, idx: u32) -> u64 {
    ((sortable(pos) as u64) << 32) | (kind << 30) | idx as u64
}

/// The position part alone: events at one position share it.
#[inline(always)]
pub(super) fn pos_key(e: u64) -> u32 {
    (e >> 32) as u32
}

#[inline(always)]
pub(super) fn key_pos(k: u32) -> f32 {
    unsortable(k)
}

#[inline(always)]
pub(super) fn kind(e: u64) -> u64 {
    (e >> 30) & 3
}

#[inline(always)]
pub(super) fn idx(e: u64) -> usize {
    (e & IDX_MASK) as usize
}

/// The same event for a triangle renumbered to `idx`.
#[inline(always)]
pub(super) fn relabel(e: u64, idx: u32) -> u64 {
    (e & !IDX_MASK) | idx as u64
}

/// Pushes the events of a (clipped) box `[lo, hi]` on one axis: one planar event when flat.
#[inline(always)]
pub(super) fn push_box(out: &mut Vec<u64>, lo: f32, hi: f32, idx: u32) {
    if lo == hi {
        out.push(make(lo, PLANAR, idx));
    } else {
        out.push(make(lo, START, idx));
        out.push(make(hi, END, idx));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_is_position_then_kind_then_index() {
        let xs = [-1e30f32, -2.5, -1e-40, -0.0, 0.0, 1e-40, 1.0, 3.4e38];
        for w in xs.windows(2) {
            assert!(sortable(w[0]) <= sortable(w[1]), "{w:?}");
        }
        assert_eq!(make(-0.0, END, 0), make(0.0, END, 0));
        for &x in &xs {
            assert_eq!(key_pos(pos_key(make(x, START, 7))), x + 0.0);
        }
        assert!(make(1.0, END, 9) < make(1.0, PLANAR, 0));
        assert!(make(1.0, PLANAR, 9) < make(1.0, START, 0));
        assert!(make(1.0, START, 9) < make(1.5, END, 0));
        let e = make(2.0, PLANAR, 12345);
        assert_eq!((kind(e), idx(e)), (PLANAR, 12345));
        assert_eq!(idx(relabel(e, 3)), 3);
        assert!(make(f32::MAX, START, (1 << 30) - 1) < u64::MAX);
    }
}
