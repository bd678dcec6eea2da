//! The 8-wide node: the boxes of up to eight children in SoA rows of floats, so that one ray tests
//! all of them with a handful of vector instructions, and what each child is.

use crate::geometry::Aabb;

/// Children per node: one AVX2 register of lanes (two SSE registers, eight scalar steps).
pub const WIDTH: usize = 8;

/// A node of eight child slots, its children's boxes as float planes in SoA rows: row `a` holds
/// the minima on axis `a` of the eight children, row `3 + a` their maxima, each the child's box
/// exactly. An unused slot has the empty box (minima `+inf`, maxima `-inf`), which no ray
/// enters. Slot `s` is `Child { word: word[s], kind: kind[s] }`. Four cache lines: floats, not
/// bytes against the node's box (112 bytes), because a plane then needs no conversion and no
/// per-node factors before its distance, which shortens the chain of dependent operations from
/// one node's load to the next (measured; see the README).
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WideNode {
    pub planes: [[f32; WIDTH]; 6],
    pub kind: [u8; WIDTH],
    pub word: [u32; WIDTH],
}

const _: () = assert!(std::mem::size_of::<WideNode>() == 256);

impl WideNode {
    /// A node with every slot unused.
    pub const EMPTY: WideNode = WideNode {
        planes: [
            [f32::INFINITY; WIDTH],
            [f32::INFINITY; WIDTH],
            [f32::INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
        ],
        kind: [Child::EMPTY.kind; WIDTH],
        word: [0; WIDTH],
    };

    /// The node over `boxes` (at most [`WIDTH`], none empty) and their `children`.
    pub fn new(boxes: &[Aabb], children: &[Child]) -> WideNode {
        debug_assert!(boxes.len() <= WIDTH && boxes.len() == children.len());
        let mut n = WideNode::EMPTY;
        for (s, b) in boxes.iter().enumerate() {
            for a in 0..3 {
                n.planes[a][s] = b.min[a];
                n.planes[3 + a][s] = b.max[a];
            }
        }
        for (s, &c) in children.iter().enumerate() {
            n.word[s] = c.word;
            n.kind[s] = c.kind;
        }
        n
    }

    /// Slot `s` (taken modulo [`WIDTH`]: the walks name slots by bit positions of an 8-bit
    /// mask, and the mask keeps the lookup free of a bounds branch).
    #[inline(always)]
    pub fn child(&self, s: usize) -> Child {
        let s = s % WIDTH;
        Child {
            word: self.word[s],
            kind: self.kind[s],
        }
    }

    /// The box of slot `s` as the walk sees it (in f64), for tests.
    pub fn child_bounds(&self, s: usize) -> ([f64; 3], [f64; 3]) {
        let at = |r: usize| self.planes[r][s] as f64;
        ([at(0), at(1), at(2)], [at(3), at(4), at(5)])
    }
}

/// What a child slot (or the root) is: a wide node, a leaf (a run of consecutive records), or
/// nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Child {
    /// The node index, or the leaf's first record.
    pub word: u32,
    /// A wide node (0), nothing (`0xFF`), or the leaf's record count `1..=`[`MAX_LEAF`].
    pub kind: u8,
}

/// Most records a leaf holds.
pub const MAX_LEAF: usize = 127;
// A leaf's count never reads as a node's kind or an unused slot's.
const _: () = assert!(MAX_LEAF < Child::NONE as usize);

impl Child {
    const INNER: u8 = 0;
    const NONE: u8 = 0xFF;

    pub const EMPTY: Child = Child {
        word: 0,
        kind: Child::NONE,
    };

    /// Wide node `i`.
    pub fn node(i: u32) -> Child {
        Child {
            word: i,
            kind: Child::INNER,
        }
    }

    /// The leaf of records `first..first + count` (`1 <= count <= MAX_LEAF`).
    pub fn leaf(first: u32, count: usize) -> Child {
        debug_assert!((1..=MAX_LEAF).contains(&count));
        Child {
            word: first,
            kind: count as u8,
        }
    }

    #[inline(always)]
    pub fn is_empty(self) -> bool {
        self.kind == Child::NONE
    }

    #[inline(always)]
    pub fn is_node(self) -> bool {
        self.kind == Child::INNER
    }

    /// The records of a leaf.
    #[inline(always)]
    pub fn records(self) -> std::ops::Range<usize> {
        self.word as usize..self.word as usize + self.kind as usize
    }
}
