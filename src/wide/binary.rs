//! The binary tree the wide nodes are collapsed from: an SAH bounding volume hierarchy over the
//! triangles' hit boxes, split by centroid (binned over the occupied centroid extent in large
//! nodes, an exact sweep in small ones), built in parallel from the root. Its leaves are runs of
//! consecutive triangles in the order the build leaves them in; that order becomes the record
//! order, so a leaf names its records directly and they share cache lines.

use super::{Child, MAX_LEAF};
use crate::error::{Result, try_vec};
use crate::geometry::{Aabb, aabb::bin_index};
#[cfg(doc)]
use crate::kernels::Primitive;
use crate::kernels::primitive::hit_box;
use glam::{Vec3, Vec4, Vec4Swizzles};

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

/// A box in four lanes (x, y, z, and a fourth that is not part of it), so that a union is two
/// vector instructions. Its lanes' minima and maxima are those of [`Aabb::union`], operand for
/// operand (`min(a, b)` is `a < b ? a : b` in both), so the build's boxes, and its trees, are
/// the same to the bit as with [`Aabb`]s.
#[derive(Clone, Copy)]
struct Box4 {
    min: Vec4,
    max: Vec4,
}

impl Box4 {
    const EMPTY: Box4 = Box4 {
        min: Vec4::INFINITY,
        max: Vec4::NEG_INFINITY,
    };

    #[inline]
    fn union(self, o: Box4) -> Box4 {
        Box4 {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    fn aabb(&self) -> Aabb {
        Aabb {
            min: self.min.truncate(),
            max: self.max.truncate(),
        }
    }

    /// [`Aabb::area`] of a box that holds an item (so is not empty), without its test for an
    /// empty box: the same products, summed in the same order.
    #[inline]
    fn area(&self) -> f32 {
        let e = self.max - self.min;
        let p = e * e.yzxw();
        2.0 * (p.x + p.y + p.z)
    }
}

/// A triangle: its hit box, and its index in the input in the boxes' fourth lanes, 32 bytes:
/// the index's low and high 16 bits as the floats of those integers (exact, normal or zero).
/// Not the index's bits as a float: most indices are then subnormal floats, which a renderer's
/// flush-to-zero and denormals-are-zero modes (MXCSR's FTZ and DAZ, which the build's threads
/// inherit from the caller's) turn into zeros wherever the compiler moves a lane through an
/// arithmetic instruction; small integers pass through any exact operation unchanged.
#[derive(Clone, Copy)]
struct Item {
    bounds: Box4,
}

impl Item {
    fn new(bounds: Aabb, tri: u32) -> Item {
        Item {
            bounds: Box4 {
                min: bounds.min.extend((tri & 0xFFFF) as f32),
                max: bounds.max.extend((tri >> 16) as f32),
            },
        }
    }

    fn tri(&self) -> u32 {
        (self.bounds.max.w as u32) << 16 | self.bounds.min.w as u32
    }

    /// Twice the centroid of the box on axis `a` (the factor does not move a split).
    fn centroid(&self, a: usize) -> f32 {
        self.bounds.min[a] + self.bounds.max[a]
    }

    /// [`Item::centroid`] on every axis at once (the fourth lane meaningless).
    fn centroids(&self) -> Vec4 {
        self.bounds.min + self.bounds.max
    }
}

/// The tree over triangles `corners`, or `None` for none. The same tree for any thread count.
pub(super) fn build(corners: &[[Vec3; 3]], block: usize) -> Result<Option<BinaryTree>> {
    let n = corners.len();
    if n == 0 {
        return Ok(None);
    }
    let mut items = try_vec::<Item>(n, "wide BVH build")?;
    items.extend(
        corners
            .iter()
            .enumerate()
            .map(|(i, p)| Item::new(hit_box(p), i as u32)),
    );
    // A binary tree over n triangles has at most 2n - 1 nodes: one list of that many slots,
    // which parallel branches fill in place (see `split`), unused slots left as they are.
    let mut bins = try_vec::<Bin>(2 * n - 1, "wide BVH build")?;
    bins.resize(2 * n - 1, Bin::UNUSED);
    split(&mut items, 0, block, &mut bins);
    let mut order = try_vec::<u32>(n, "wide BVH build")?;
    order.extend(items.iter().map(Item::tri));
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
    let bounds = items
        .iter()
        .fold(Box4::EMPTY, |b, it| b.union(it.bounds))
        .aabb();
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
/// leaves the items sorted on the axis chosen. Sorted as keys of eight bytes (the centroid's
/// order, then the item's place: equal centroids keep their order), not as items of 32.
fn sweep(items: &mut [Item], bounds: &Aabb, block: usize) -> Cut {
    let n = items.len();
    debug_assert!(n <= SWEEP_MAX);
    let inv_area = inverse_area(bounds);
    let mut best = (f32::INFINITY, 0, n / 2);
    let mut above = [0.0f32; SWEEP_MAX];
    let mut keys = [[0u64; SWEEP_MAX]; 3];
    for (k, it) in items.iter().enumerate() {
        let c = it.centroids().to_array();
        for axis in 0..3 {
            keys[axis][k] = u64::from(ordered(c[axis])) << 32 | k as u64;
        }
    }
    for (axis, keys) in keys.iter_mut().enumerate() {
        let keys = &mut keys[..n];
        keys.sort_unstable();
        let item = |k: usize| &items[keys[k] as u32 as usize];
        let mut b = Box4::EMPTY;
        for k in (1..n).rev() {
            b = b.union(item(k).bounds);
            above[k] = b.area();
        }
        let mut b = Box4::EMPTY;
        for (k, &above) in above.iter().enumerate().take(n).skip(1) {
            b = b.union(item(k - 1).bounds);
            let cost = STEP_COST
                + (b.area() * leaf_cost(k, block) + above * leaf_cost(n - k, block)) * inv_area;
            if cost < best.0 {
                best = (cost, axis, k);
            }
        }
    }
    let mut sorted = [Item::new(Aabb::EMPTY, 0); SWEEP_MAX];
    for (to, key) in sorted.iter_mut().zip(&keys[best.1][..n]) {
        *to = items[*key as u32 as usize];
    }
    items.copy_from_slice(&sorted[..n]);
    Cut {
        cost: best.0,
        count: best.2,
    }
}

/// An unsigned integer of the same order as `x` ([`f32::total_cmp`]'s): negatives' bits
/// inverted, positives' sign bit set.
fn ordered(x: f32) -> u32 {
    let b = x.to_bits();
    if b >> 31 != 0 { !b } else { b | 1 << 31 }
}

fn inverse_area(bounds: &Aabb) -> f32 {
    let area = bounds.area();
    if area > 0.0 { 1.0 / area } else { 0.0 }
}

/// The cheapest cut between [`BINS`] bins of the centroids' extent on some axis, applied to the
/// items (partitioned in place); `None` when the centroids coincide.
fn binned(items: &mut [Item], bounds: &Aabb, block: usize) -> Option<Cut> {
    let n = items.len();
    // `c.min(lo)`, not `lo.min(c)`: where a centroid is NaN the vector minimum keeps its second
    // operand, so the extent is that of the other centroids, as `f32::min` keeps it.
    let (lo, hi) = items
        .iter()
        .fold((Vec4::INFINITY, Vec4::NEG_INFINITY), |(lo, hi), it| {
            let c = it.centroids();
            (c.min(lo), c.max(hi))
        });
    // Bin of centroid c on axis a: (c - lo) * scale, the last bin closed.
    let scale = Vec3::from_array([0, 1, 2].map(|a| {
        let e = hi[a] - lo[a];
        if e > 0.0 { BINS as f32 / e } else { 0.0 }
    }))
    .extend(0.0);
    let bin = |it: &Item, a: usize| bin_index::<BINS>((it.centroid(a) - lo[a]) * scale[a]);
    let mut count = [[0u32; BINS]; 3];
    let mut boxes = [[Box4::EMPTY; BINS]; 3];
    for it in items.iter() {
        // All three axes' offsets at once; the same values as `bin`'s.
        let x = ((it.centroids() - lo) * scale).to_array();
        for a in 0..3 {
            let b = bin_index::<BINS>(x[a]);
            count[a][b] += 1;
            boxes[a][b] = boxes[a][b].union(it.bounds);
        }
    }
    let inv_area = inverse_area(bounds);
    let mut best: Option<(f32, usize, usize)> = None;
    for a in (0..3).filter(|&a| scale[a] > 0.0) {
        let mut above = [0.0f32; BINS];
        let mut b = Box4::EMPTY;
        for k in (1..BINS).rev() {
            b = b.union(boxes[a][k]);
            // Empty where no item lies at or above bin k; read only where one does.
            above[k] = b.area();
        }
        let (mut b, mut below) = (Box4::EMPTY, 0usize);
        for k in 1..BINS {
            b = b.union(boxes[a][k - 1]);
            below += count[a][k - 1] as usize;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-lane boxes give the unions and areas of [`Aabb`]'s to the bit (the build's trees
    /// depend on nothing else of them), NaN corners and empty boxes included, and an item keeps
    /// its triangle's index through the moves of a build.
    #[test]
    fn four_lane_boxes_are_aabbs_to_the_bit() {
        let mut rng = crate::test_rng::TestRng::new(17);
        let mut rnd = || {
            let x = rng.unit();
            match rng.next_u64() % 16 {
                0 => f32::NAN,
                1 => -0.0,
                2 => 1e30 * x,
                _ => x * 10.0 - 5.0,
            }
        };
        let mut aabb = Aabb::EMPTY;
        let mut four = Box4::EMPTY;
        for k in 0..10_000u32 {
            let p = [0, 1].map(|_| Vec3::new(rnd(), rnd(), rnd()));
            let b = Aabb::from_points(&p);
            let item = Item::new(b, k.wrapping_mul(2_654_435_761));
            assert_eq!(item.tri(), k.wrapping_mul(2_654_435_761));
            aabb = aabb.union(b);
            four = four.union(item.bounds);
            let got = four.aabb();
            for a in 0..3 {
                assert_eq!(got.min[a].to_bits(), aabb.min[a].to_bits());
                assert_eq!(got.max[a].to_bits(), aabb.max[a].to_bits());
                assert_eq!(item.centroids()[a].to_bits(), item.centroid(a).to_bits());
            }
            if !b.is_empty() {
                assert_eq!(item.bounds.area().to_bits(), b.area().to_bits());
            }
            if k % 1000 == 999 {
                aabb = Aabb::EMPTY;
                four = Box4::EMPTY;
            }
        }
    }
}
