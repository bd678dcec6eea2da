//! The 8-wide node: the boxes of up to eight children in SoA rows of bytes, so that one ray tests
//! all of them with a handful of vector instructions, and what each child is.

use crate::geometry::Aabb;

/// Children per node: one AVX2 register of lanes (two SSE registers, eight scalar steps).
pub const WIDTH: usize = 8;

/// A node of eight child slots, its children's boxes quantized to bytes against the node's
/// own box (Ylitie, Karras and Laine 2017): on axis `a`, child `s` spans
/// `origin[a] + q[a][s] * scale[a]` to `origin[a] + q[3 + a][s] * scale[a]`, each `scale` a power
/// of two, each plane rounded outward so that the box holds the child's. An unused slot has the
/// empty box (minima 1, maxima 0), which no ray enters. Slot `s` is
/// `Child { word: word[s], kind: kind[s] }`.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WideNode {
    pub origin: [f32; 3],
    pub scale: [f32; 3],
    pub q: [[u8; WIDTH]; 6],
    pub kind: [u8; WIDTH],
    pub word: [u32; WIDTH],
}

const _: () = assert!(std::mem::size_of::<WideNode>() == 112);

impl WideNode {
    /// A node with every slot unused.
    pub const EMPTY: WideNode = WideNode {
        origin: [0.0; 3],
        scale: [1.0; 3],
        q: [
            [1; WIDTH], [1; WIDTH], [1; WIDTH], [0; WIDTH], [0; WIDTH], [0; WIDTH],
        ],
        kind: [Child::EMPTY.kind; WIDTH],
        word: [0; WIDTH],
    };

    /// The node over `boxes` (at most [`WIDTH`], none empty) and their `children`.
    pub fn new(boxes: &[Aabb], children: &[Child]) -> WideNode {
        debug_assert!(boxes.len() <= WIDTH && boxes.len() == children.len());
        let mut n = WideNode::EMPTY;
        let all = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
        for a in 0..3 {
            let origin = all.min[a];
            let extent = all.max[a] as f64 - origin as f64;
            // The smallest power of two that spans the extent in 255 steps.
            let mut scale = (extent / 255.0).max(f64::from(f32::MIN_POSITIVE));
            scale = 2f64.powi(scale.log2().ceil() as i32);
            while 255.0 * scale < extent {
                scale *= 2.0;
            }
            n.origin[a] = origin;
            n.scale[a] = scale as f32;
            for (s, b) in boxes.iter().enumerate() {
                // Exact in f64: a difference of floats divided by a power of two.
                let lo = ((b.min[a] as f64 - origin as f64) / scale).floor();
                let hi = ((b.max[a] as f64 - origin as f64) / scale).ceil();
                n.q[a][s] = lo.clamp(0.0, 255.0) as u8;
                n.q[3 + a][s] = hi.clamp(0.0, 255.0) as u8;
            }
        }
        for (s, &c) in children.iter().enumerate() {
            n.word[s] = c.word;
            n.kind[s] = c.kind;
        }
        n
    }

    /// A bit per unused slot (slot 0 in bit 0): the high bits of the kind bytes, set for an
    /// unused slot's `0xFF` alone (a leaf holds at most [`MAX_LEAF`] = 127 records), gathered
    /// with one movemask (two instructions), cheap enough for every node a ray visits.
    #[inline(always)]
    pub fn unused_slots(&self) -> u32 {
        crate::kernels::high_bits(&self.kind)
    }

    #[inline(always)]
    pub fn child(&self, s: usize) -> Child {
        Child {
            word: self.word[s],
            kind: self.kind[s],
        }
    }

    /// The box of slot `s` as the walk sees it (exactly, in f64), for tests.
    pub fn child_bounds(&self, s: usize) -> ([f64; 3], [f64; 3]) {
        let at =
            |a: usize, r: usize| self.origin[a] as f64 + self.q[r][s] as f64 * self.scale[a] as f64;
        (
            [at(0, 0), at(1, 1), at(2, 2)],
            [at(0, 3), at(1, 4), at(2, 5)],
        )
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
// A kind byte's high bit marks an unused slot alone (`WideNode::unused_slots`).
const _: () = assert!(MAX_LEAF < 0x80);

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
