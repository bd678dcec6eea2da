//! Compact 8-byte kd-tree nodes.
//!
//! ```text
//! word bits 0-1 : 0, 1, 2 = inner node split on that axis; 3 = leaf
//! inner  word >> 2 = index of the first of two adjacent children (below, then above the plane)
//!        data      = split position (f32 bits)
//! leaf   word >> 2 = number of triangles
//!        data      = one triangle: its TriAccel index itself (no reference slot);
//!                    more: index of the first of `count` slots in the reference array
//! ```

/// One kd-tree node, inner or leaf.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KdNode {
    word: u32,
    data: u32,
}

const _: () = assert!(std::mem::size_of::<KdNode>() == 8);

const LEAF: u32 = 3;

/// Most children index / leaf count a node can encode.
pub const MAX_NODE_INDEX: u32 = (1 << 30) - 1;

impl KdNode {
    /// An inner node splitting `axis` at `split`; its children are `first_child`, `first_child+1`.
    #[inline]
    pub fn inner(axis: usize, split: f32, first_child: u32) -> KdNode {
        debug_assert!(axis < 3 && first_child <= MAX_NODE_INDEX);
        KdNode {
            word: (first_child << 2) | axis as u32,
            data: split.to_bits(),
        }
    }

    /// A leaf of `count` triangles: `first` is the triangle itself when `count == 1`, else the
    /// first reference slot (ignored when `count == 0`).
    #[inline]
    pub fn leaf(count: u32, first: u32) -> KdNode {
        debug_assert!(count <= MAX_NODE_INDEX);
        KdNode {
            word: (count << 2) | LEAF,
            data: if count == 0 { 0 } else { first },
        }
    }

    #[inline(always)]
    pub fn is_leaf(&self) -> bool {
        self.word & 3 == LEAF
    }

    /// Split axis of an inner node.
    #[inline(always)]
    pub fn axis(&self) -> usize {
        (self.word & 3) as usize
    }

    #[inline(always)]
    pub fn split(&self) -> f32 {
        f32::from_bits(self.data)
    }

    #[inline(always)]
    pub fn first_child(&self) -> usize {
        (self.word >> 2) as usize
    }

    #[inline(always)]
    pub fn count(&self) -> usize {
        (self.word >> 2) as usize
    }

    /// First reference slot of a leaf of two or more triangles.
    #[inline(always)]
    pub fn first_ref(&self) -> usize {
        self.data as usize
    }

    /// The TriAccel indices of a leaf.
    #[inline(always)]
    pub fn prims<'a>(&'a self, refs: &'a [u32]) -> &'a [u32] {
        match self.count() {
            0 => &[],
            1 => std::slice::from_ref(&self.data),
            n => &refs[self.data as usize..self.data as usize + n],
        }
    }
}
