//! The binary tree the wide nodes are collapsed from: an SAH bounding volume hierarchy over the
//! triangles' hit boxes, split by centroid (binned over the occupied centroid extent in large
//! nodes, an exact sweep in small ones), built in parallel from the root. Its leaves are runs of
//! consecutive triangles in the order the build leaves them in; that order becomes the record
//! order, so a leaf names its records directly and they share cache lines.

use super::{Child, MAX_LEAF};
use crate::error::{Result, try_vec};
use crate::geometry::Aabb;
#[cfg(doc)]
use crate::kernels::Primitive;
use crate::kernels::primitive::hit_box;
use glam::Vec3;

/// A node of the binary tree: its box and how many triangles its subtree holds, a run of
/// consecutive records (so any subtree can also be made one leaf), and whether it is a leaf.
/// Its children are where [`split`] puts them, and its first record follows from the walk
/// down to it (see [`kind`]), so it names neither: 28 bytes a slot, `2n - 1` slots.
#[derive(Clone, Copy, Debug)]
pub(super) struct Bin {
    pub bounds: Aabb,
    /// The count, and [`Bin::LEAF`].
    count_leaf: u32,
}

/// A binary node (its index in the `Bin` list) and the first record of its subtree.
#[derive(Clone, Copy, Debug)]
pub(super) struct At {
    pub bin: u32,
    pub first: u32,
}

/// What a binary node is.
#[derive(Clone, Copy, Debug)]
pub(super) enum BinKind {
    /// Its two children.
    Inner(At, At),
    Leaf(Child),
}

impl Bin {
    const LEAF: u32 = 1 << 31;

    /// A slot no node was put in (a subtree of leaves of several triangles uses fewer than
    /// the slots it was given); nothing refers to it.
    const UNUSED: Bin = Bin {
        bounds: Aabb::EMPTY,
        count_leaf: Bin::LEAF,
    };

    fn new(bounds: Aabb, count: usize, leaf: bool) -> Bin {
        debug_assert!(count < Bin::LEAF as usize);
        Bin {
            bounds,
            count_leaf: count as u32 | if leaf { Bin::LEAF } else { 0 },
        }
    }

    pub fn count(&self) -> u32 {
        self.count_leaf & !Bin::LEAF
    }

    pub fn is_leaf(&self) -> bool {
        self.count_leaf & Bin::LEAF != 0
    }
}

/// What node `at` of `bins` is: a leaf of its triangles, or an inner node whose first child
/// follows it (with the same first record) and whose second follows the first child's `2c - 1`
/// slots (`c` its count; the second's records follow the first's).
pub(super) fn kind(bins: &[Bin], at: At) -> BinKind {
    let b = &bins[at.bin as usize];
    if b.is_leaf() {
        return BinKind::Leaf(Child::leaf(at.first, b.count() as usize));
    }
    let lo = at.bin + 1;
    let c = bins[lo as usize].count();
    BinKind::Inner(
        At {
            bin: lo,
            first: at.first,
        },
        At {
            bin: lo + 2 * c - 1,
            first: at.first + c,
        },
    )
}

/// The tree over a scene's triangles: its nodes (root `root`) and the triangles in leaf order,
/// `order[record] = triangle`.
pub(super) struct BinaryTree {
    pub bins: Vec<Bin>,
    pub root: At,
    pub order: Vec<u32>,
}

/// Cost of a binary step relative to one triangle test, in the SAH. Rays starting on a surface
/// (diffuse bounces, next-event rays) spend most in the leaves around their origin, so small
/// leaves pay (measured against 2, which makes fewer nodes; see the README).
const STEP_COST: f32 = 1.0;

/// Cost of a leaf test of up to `block` triangles at once, relative to one triangle test, in
/// the SAH: the single-ray walk tests a leaf in blocks of the intersector's
/// [`Primitive::LEAF_BLOCK`] (measured against 1.0 and 2.0; see the README).
const BLOCK_COST: f32 = 1.5;

/// The SAH cost of a leaf of `n` triangles tested `block` at a time (a triangle alone: one).
fn leaf_cost(n: usize, block: usize) -> f32 {
    if block == 1 {
        n as f32
    } else {
        n.div_ceil(block) as f32 * BLOCK_COST
    }
}

/// Below this depth splits follow the SAH; deeper, the median of the longest axis, so that the
/// tree stays within [`MAX_DEPTH`] on any input.
const SAH_DEPTH: usize = 32;

/// Deepest the binary tree (and so the wide tree) gets: the SAH levels, then median splits of at
/// most 2^32 triangles.
pub const MAX_DEPTH: usize = SAH_DEPTH + 33;

/// Nodes of at most this many triangles are split by an exact sweep over their sorted
/// centroids; larger ones by [`BINS`] bins per axis.
const SWEEP_MAX: usize = 32;
const BINS: usize = 32;

/// Nodes of at least this many triangles build their two subtrees in parallel.
const PARALLEL_MIN: usize = 4096;

/// A triangle: its index in the input and its hit box.
#[derive(Clone, Copy)]
struct Item {
    bounds: Aabb,
    tri: u32,
}

impl Item {
    /// Twice the centroid of the box on axis `a` (the factor does not move a split).
    fn centroid(&self, a: usize) -> f32 {
        self.bounds.min[a] + self.bounds.max[a]
    }
}

/// The tree over triangles `corners`, or `None` for none. The same tree for any thread count.
pub(super) fn build(corners: &[[Vec3; 3]], block: usize) -> Result<Option<BinaryTree>> {
    let n = corners.len();
    if n == 0 {
        return Ok(None);
    }
    let mut items = try_vec::<Item>(n, "wide BVH build")?;
    items.extend(corners.iter().enumerate().map(|(i, p)| Item {
        bounds: hit_box(p),
        tri: i as u32,
    }));
    // A binary tree over n triangles has at most 2n - 1 nodes: one list of that many slots,
    // which parallel branches fill in place (see `split`), unused slots left as they are.
    let mut bins = try_vec::<Bin>(2 * n - 1, "wide BVH build")?;
    bins.resize(2 * n - 1, Bin::UNUSED);
    split(&mut items, 0, block, &mut bins);
    let mut order = try_vec::<u32>(n, "wide BVH build")?;
    order.extend(items.iter().map(|it| it.tri));
    let root = At { bin: 0, first: 0 };
    Ok(Some(BinaryTree { bins, root, order }))
}

/// The subtree over `items` at `depth`, in `slots` (`2 * items.len() - 1` of them): its root in
/// the first, the subtree below of the first `c` items in the next `2c - 1`, the other in the
/// rest, so that the two are built at once without a list of their own or a copy. Reorders
/// `items` into leaf order.
fn split(items: &mut [Item], depth: usize, block: usize, slots: &mut [Bin]) {
    let n = items.len();
    debug_assert_eq!(slots.len(), 2 * n - 1);
    let bounds = items.iter().fold(Aabb::EMPTY, |b, it| b.union(it.bounds));
    if n == 1 {
        slots[0] = Bin::new(bounds, n, true);
        return;
    }
    let cut = if depth >= SAH_DEPTH {
        None
    } else if n <= SWEEP_MAX {
        Some(sweep(items, &bounds, block))
    } else {
        binned(items, &bounds, block)
    };
    let count = match cut {
        Some(c) if c.cost >= leaf_cost(n, block) && n <= MAX_LEAF => {
            slots[0] = Bin::new(bounds, n, true);
            return;
        }
        Some(c) => c.count,
        // Too deep, or every centroid in one place: the median of the longest axis.
        None => {
            let axis = bounds.extent().max_position();
            items.select_nth_unstable_by(n / 2, |p, q| {
                p.centroid(axis).total_cmp(&q.centroid(axis))
            });
            n / 2
        }
    };
    let (lo, hi) = items.split_at_mut(count);
    let (root, below) = slots.split_first_mut().expect("2n - 1 >= 1 slots");
    let (lo_slots, hi_slots) = below.split_at_mut(2 * count - 1);
    if n >= PARALLEL_MIN {
        rayon::join(
            || split(lo, depth + 1, block, lo_slots),
            || split(hi, depth + 1, block, hi_slots),
        );
    } else {
        split(lo, depth + 1, block, lo_slots);
        split(hi, depth + 1, block, hi_slots);
    }
    *root = Bin::new(bounds, n, false);
}

/// A split of a node's items, applied to them: the first `count` go below. `cost` in triangle
/// tests, by the SAH.
#[derive(Clone, Copy)]
struct Cut {
    cost: f32,
    count: usize,
}

/// The cheapest cut by an exact sweep over the items sorted by centroid on each axis in turn;
/// leaves the items sorted on the axis chosen.
fn sweep(items: &mut [Item], bounds: &Aabb, block: usize) -> Cut {
    let n = items.len();
    let inv_area = inverse_area(bounds);
    let mut best = (f32::INFINITY, 0, n / 2);
    let mut above = [0.0f32; SWEEP_MAX];
    for axis in 0..3 {
        sort_on(items, axis);
        let mut b = Aabb::EMPTY;
        for k in (1..n).rev() {
            b = b.union(items[k].bounds);
            above[k] = b.area();
        }
        let mut b = Aabb::EMPTY;
        for k in 1..n {
            b = b.union(items[k - 1].bounds);
            let cost = STEP_COST
                + (b.area() * leaf_cost(k, block) + above[k] * leaf_cost(n - k, block)) * inv_area;
            if cost < best.0 {
                best = (cost, axis, k);
            }
        }
    }
    if best.1 != 2 {
        sort_on(items, best.1);
    }
    Cut {
        cost: best.0,
        count: best.2,
    }
}

fn sort_on(items: &mut [Item], axis: usize) {
    items.sort_unstable_by(|p, q| p.centroid(axis).total_cmp(&q.centroid(axis)));
}

fn inverse_area(bounds: &Aabb) -> f32 {
    let area = bounds.area();
    if area > 0.0 { 1.0 / area } else { 0.0 }
}

/// The cheapest cut between [`BINS`] bins of the centroids' extent on some axis, applied to the
/// items (partitioned in place); `None` when the centroids coincide.
fn binned(items: &mut [Item], bounds: &Aabb, block: usize) -> Option<Cut> {
    let n = items.len();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for it in items.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(it.centroid(a));
            hi[a] = hi[a].max(it.centroid(a));
        }
    }
    // Bin of centroid c on axis a: (c - lo) * scale, the last bin closed.
    let scale = [0, 1, 2].map(|a| {
        let e = hi[a] - lo[a];
        if e > 0.0 { BINS as f32 / e } else { 0.0 }
    });
    let bin = |it: &Item, a: usize| (((it.centroid(a) - lo[a]) * scale[a]) as usize).min(BINS - 1);
    let mut count = [[0usize; BINS]; 3];
    let mut boxes = [[Aabb::EMPTY; BINS]; 3];
    for it in items.iter() {
        for a in 0..3 {
            let b = bin(it, a);
            count[a][b] += 1;
            boxes[a][b] = boxes[a][b].union(it.bounds);
        }
    }
    let inv_area = inverse_area(bounds);
    let mut best: Option<(f32, usize, usize)> = None;
    for a in (0..3).filter(|&a| scale[a] > 0.0) {
        let mut above = [0.0f32; BINS];
        let mut b = Aabb::EMPTY;
        for k in (1..BINS).rev() {
            b = b.union(boxes[a][k]);
            above[k] = b.area();
        }
        let (mut b, mut below) = (Aabb::EMPTY, 0usize);
        for k in 1..BINS {
            b = b.union(boxes[a][k - 1]);
            below += count[a][k - 1];
            if below == 0 || below == n {
                continue;
            }
            let cost = STEP_COST
                + (b.area() * leaf_cost(below, block) + above[k] * leaf_cost(n - below, block))
                    * inv_area;
            if best.is_none_or(|(c, ..)| cost < c) {
                best = Some((cost, a, k));
            }
        }
    }
    let (cost, a, k) = best?;
    // In place, keeping nothing of the order within a side.
    let (mut i, mut j) = (0, n);
    while i < j {
        if bin(&items[i], a) < k {
            i += 1;
        } else {
            j -= 1;
            items.swap(i, j);
        }
    }
    Some(Cut { cost, count: i })
}
