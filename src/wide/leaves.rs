//! The binary tree the wide nodes are collapsed from: the kd-tree's inner nodes with their empty
//! sides dropped, and below each kd leaf an SAH split of its triangles for a single ray (boxes of
//! the triangles within the cell, split by centroid).

use super::{Child, MAX_LEAF, hit_box};
use crate::geometry::Aabb;
use crate::kdtree::{KdNode, KdTree};
use glam::Vec3;
use rayon::prelude::*;

/// A node of the binary tree, with its box.
#[derive(Clone, Copy, Debug)]
pub(super) struct Bin {
    pub bounds: Aabb,
    pub kind: BinKind,
}

#[derive(Clone, Copy, Debug)]
pub(super) enum BinKind {
    /// The indices of the two children in the `Bin` list.
    Inner(u32, u32),
    Leaf(Child),
}

/// Cost of a binary step relative to one triangle test, in the leaf split's SAH. At 1 the leaves
/// come out of one or two triangles: tests, each a dependent load of its record, are what a ray
/// starting on a surface spends most on, so rays of diffuse bounces gain most from small leaves
/// (measured on Bunny against 2 and 4, which make fewer nodes and cost less memory).
const STEP_COST: f32 = 1.0;

/// Leaves with more triangles than this are split whatever the cost model says (a child's
/// count is a byte).
const MAX_SPLIT_LEAF: usize = MAX_LEAF;

/// Below this depth within a kd leaf, splits are at the median, so that the binary tree stays
/// within [`MAX_DEPTH`] on any leaf.
const SAH_DEPTH: usize = 32;

/// Deepest the binary tree (and so the wide tree) gets: the kd-tree's depth limit, plus
/// 32 SAH splits and 32 median ones within a leaf.
pub const MAX_DEPTH: usize = crate::kdtree::MAX_DEPTH_LIMIT as usize + SAH_DEPTH + 32;

/// Appends the binary tree of the kd-tree to `bins` and returns its root, or `None` when the
/// tree holds no triangle. Reorders each kd leaf's references to the order of its split.
///
/// The kd leaves are split in parallel (each alone: its own references and cell), then put
/// together in walk order, so the result does not depend on the thread count.
pub(super) fn from_kd(
    tree: &mut KdTree,
    corners: &[[Vec3; 3]],
    bins: &mut Vec<Bin>,
) -> Option<u32> {
    let KdTree {
        nodes,
        refs,
        bounds,
        ..
    } = tree;
    let mut jobs = Vec::new();
    leaves_to_split(nodes, 0, *bounds, &mut jobs);
    let refs_in: &[u32] = refs;
    let splits: Vec<LeafSplit> = jobs
        .par_iter()
        .map(|&(i, cell)| {
            let n = nodes[i];
            let leaf = &refs_in[n.first_ref()..n.first_ref() + n.count()];
            split_leaf(leaf, n.first_ref() as u32, corners, &cell)
        })
        .collect();
    let mut splits = splits.into_iter();
    join(nodes, refs, corners, 0, *bounds, &mut splits, bins)
}

/// The kd leaves of two or more triangles below node `i` (cell `cell`), with their cells, in walk
/// order (below child first).
fn leaves_to_split(nodes: &[KdNode], i: usize, cell: Aabb, out: &mut Vec<(usize, Aabb)>) {
    let n = nodes[i];
    if n.is_leaf() {
        if n.count() >= 2 {
            out.push((i, cell));
        }
        return;
    }
    let [below, above] = children_cells(&n, cell);
    leaves_to_split(nodes, n.first_child(), below, out);
    leaves_to_split(nodes, n.first_child() + 1, above, out);
}

fn children_cells(n: &KdNode, cell: Aabb) -> [Aabb; 2] {
    let (a, s) = (n.axis(), n.split());
    let (mut below, mut above) = (cell, cell);
    below.max[a] = s;
    above.min[a] = s;
    [below, above]
}

/// The binary tree of kd node `i`'s subtree appended to `bins`: the inner nodes with an empty side
/// dropped, and each split leaf (the next of `splits`, in walk order) moved in.
fn join(
    nodes: &[KdNode],
    refs: &mut [u32],
    corners: &[[Vec3; 3]],
    i: usize,
    cell: Aabb,
    splits: &mut impl Iterator<Item = LeafSplit>,
    bins: &mut Vec<Bin>,
) -> Option<u32> {
    let n = nodes[i];
    if n.is_leaf() {
        let first = n.first_ref();
        return match n.count() {
            0 => None,
            1 => Some(push(
                bins,
                hit_box(&corners[first], &cell),
                BinKind::Leaf(Child::record(first as u32)),
            )),
            count => {
                let split = splits
                    .next()
                    .expect("a split for every leaf of two or more");
                refs[first..first + count].copy_from_slice(&split.order);
                let at = bins.len() as u32;
                bins.extend(split.bins.iter().map(|b| Bin {
                    bounds: b.bounds,
                    kind: match b.kind {
                        BinKind::Inner(l, h) => BinKind::Inner(l + at, h + at),
                        leaf => leaf,
                    },
                }));
                Some(split.root + at)
            }
        };
    }
    let [below, above] = children_cells(&n, cell);
    let c = n.first_child();
    let lo = join(nodes, refs, corners, c, below, splits, bins);
    let hi = join(nodes, refs, corners, c + 1, above, splits, bins);
    match (lo, hi) {
        (Some(l), Some(h)) => {
            let b = bins[l as usize].bounds.union(bins[h as usize].bounds);
            Some(push(bins, b, BinKind::Inner(l, h)))
        }
        (one, None) | (None, one) => one,
    }
}

fn push(bins: &mut Vec<Bin>, bounds: Aabb, kind: BinKind) -> u32 {
    bins.push(Bin { bounds, kind });
    (bins.len() - 1) as u32
}

/// A triangle of a kd leaf: its reference and its box within the cell.
#[derive(Clone, Copy)]
struct Item {
    bounds: Aabb,
    record: u32,
}

impl Item {
    fn centroid(&self, a: usize) -> f32 {
        self.bounds.min[a] + self.bounds.max[a]
    }
}

/// A kd leaf split for one ray: its binary tree (indices within `bins`, root `root`) and its
/// references in the order of the split.
struct LeafSplit {
    bins: Vec<Bin>,
    root: u32,
    order: Vec<u32>,
}

/// The split of the kd leaf whose references are `leaf` (slots from `first`, cell `cell`).
fn split_leaf(leaf: &[u32], first: u32, corners: &[[Vec3; 3]], cell: &Aabb) -> LeafSplit {
    let mut items: Vec<Item> = leaf
        .iter()
        .map(|&r| Item {
            bounds: hit_box(&corners[r as usize], cell),
            record: r,
        })
        .collect();
    let mut bins = Vec::with_capacity(2 * leaf.len());
    let root = split(&mut items, first, 0, &mut bins);
    LeafSplit {
        bins,
        root,
        order: items.iter().map(|it| it.record).collect(),
    }
}

/// Where to cut a list of items sorted along `axis`: the first `count` go below.
#[derive(Clone, Copy)]
struct Cut {
    cost: f32,
    axis: usize,
    count: usize,
}

fn split(items: &mut [Item], first: u32, depth: usize, bins: &mut Vec<Bin>) -> u32 {
    let n = items.len();
    let bounds = items.iter().fold(Aabb::EMPTY, |b, it| b.union(it.bounds));
    if n == 1 {
        // The record itself, not its reference slot: one dependent load fewer.
        return push(bins, bounds, BinKind::Leaf(Child::record(items[0].record)));
    }
    let cut = if depth < SAH_DEPTH {
        best_cut(items, &bounds)
    } else {
        let axis = bounds.extent().max_position();
        Cut {
            cost: 0.0,
            axis,
            count: n / 2,
        }
    };
    if cut.cost >= n as f32 && n <= MAX_SPLIT_LEAF {
        return push(bins, bounds, BinKind::Leaf(Child::refs(first, n)));
    }
    items.sort_unstable_by(|p, q| p.centroid(cut.axis).total_cmp(&q.centroid(cut.axis)));
    let (lo, hi) = items.split_at_mut(cut.count);
    let l = split(lo, first, depth + 1, bins);
    let h = split(hi, first + cut.count as u32, depth + 1, bins);
    push(bins, bounds, BinKind::Inner(l, h))
}

/// The cheapest cut by the SAH over the three axes (in triangle tests), items sorted by
/// centroid on each in turn.
fn best_cut(items: &mut [Item], bounds: &Aabb) -> Cut {
    let n = items.len();
    let area = bounds.area();
    let inv_area = if area > 0.0 { 1.0 / area } else { 0.0 };
    let mut best = Cut {
        cost: f32::INFINITY,
        axis: 0,
        count: n / 2,
    };
    let mut above = vec![0.0f32; n];
    for axis in 0..3 {
        items.sort_unstable_by(|p, q| p.centroid(axis).total_cmp(&q.centroid(axis)));
        let mut b = Aabb::EMPTY;
        for k in (1..n).rev() {
            b = b.union(items[k].bounds);
            above[k] = b.area();
        }
        let mut b = Aabb::EMPTY;
        for k in 1..n {
            b = b.union(items[k - 1].bounds);
            let cost = STEP_COST + (b.area() * k as f32 + above[k] * (n - k) as f32) * inv_area;
            if cost < best.cost {
                best = Cut {
                    cost,
                    axis,
                    count: k,
                };
            }
        }
    }
    best
}
