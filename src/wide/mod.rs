//! The wide BVH single rays walk, derived from the kd-tree (the build stays the kd-tree's).
//!
//! A kd-tree step decides one plane per dependent load; a single ray takes dozens of them, and
//! the kd leaves, sized for 16-ray packets, hold many triangles. Here each kd leaf is split
//! further, for one ray, into small groups of its triangles (an SAH over their boxes within the
//! cell); the kd-tree's inner nodes and those splits are then collapsed, a few levels at a time,
//! into nodes of up to eight children whose boxes a ray tests at once. Every box is shrunk from
//! the cell to what it holds: its triangles' boxes within the cell. The groups are ranges of the
//! kd leaves' own reference lists (reordered within each leaf, which the packets do not mind), so
//! references and records are shared, and only the wide nodes cost memory.
//!
//! Every box is widened by a margin that covers where the hit tests still report a hit: the edge
//! tolerance around each triangle ([`EDGE_TOLERANCE`]) and a few ulps of its coordinates. A ray
//! whose test reports a hit on a triangle then enters a box of that triangle's leaf at a
//! distance no greater than the hit, which is what makes this walk find the hit the kd-tree walk
//! of a packet finds.

mod leaves;
pub mod node;

pub use leaves::MAX_DEPTH;
pub use node::{Child, MAX_LEAF, WIDTH, WideNode};

use crate::error::{Result, try_vec};
use crate::geometry::Aabb;
use crate::kdtree::KdTree;
use crate::kernels::primitive::EDGE_TOLERANCE;
use glam::Vec3;
use leaves::{Bin, BinKind};

/// The wide nodes over a kd-tree's leaves.
#[derive(Clone, Debug)]
pub struct WideBvh {
    /// Root first; children after their parent, depth first.
    pub nodes: Vec<WideNode>,
    /// A wide node, a leaf (a scene of a few triangles) or nothing (no triangle).
    pub root: Child,
}

impl WideBvh {
    /// No triangle.
    pub const EMPTY: WideBvh = WideBvh {
        nodes: Vec::new(),
        root: Child::EMPTY,
    };

    pub fn bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<WideNode>()
    }

    /// Builds the wide BVH over `tree`, whose leaves index triangles with corners `corners` (in
    /// the records' order, as after [`KdTree::renumber`]). Reorders the references within each
    /// of the tree's leaves.
    pub fn build(tree: &mut KdTree, corners: &[[Vec3; 3]]) -> Result<WideBvh> {
        let mut bins = try_vec::<Bin>(2 * tree.references as usize + 1, "wide BVH build")?;
        let Some(root) = leaves::from_kd(tree, corners, &mut bins) else {
            return Ok(WideBvh::EMPTY);
        };
        // About one wide node per six leaves; reserved generously, then trimmed.
        let mut nodes = try_vec::<WideNode>(bins.len() / 8 + 1, "wide BVH nodes")?;
        let root = match bins[root as usize].kind {
            BinKind::Leaf(l) => l,
            BinKind::Inner(..) => collapse(&bins, root, &mut nodes),
        };
        // A copy that cannot be had just keeps the room.
        if nodes.len() < nodes.capacity()
            && let Ok(mut exact) = try_vec::<WideNode>(nodes.len(), "wide BVH nodes")
        {
            exact.extend_from_slice(&nodes);
            nodes = exact;
        }
        Ok(WideBvh { nodes, root })
    }
}

/// How far outside a triangle's box `b` a hit test may still report a hit on it: the edge
/// tolerance in barycentric units (twice over, for a margin), and four ulps of its coordinates
/// for the rounding of the test and of the box test itself.
fn margin(b: &Aabb) -> f32 {
    let size = b.extent().max_element();
    let magnitude = b.min.abs().max(b.max.abs()).max_element();
    2.0 * EDGE_TOLERANCE * size + 4.0 * f32::EPSILON * magnitude
}

/// The box within `cell` where a hit test may report a hit on triangle `p`.
fn hit_box(p: &[Vec3; 3], cell: &Aabb) -> Aabb {
    let tri = Aabb::from_points(p);
    let m = Vec3::splat(margin(&tri));
    let widen = |b: &Aabb| Aabb {
        min: b.min - m,
        max: b.max + m,
    };
    widen(&tri).intersection(widen(cell))
}

/// The wide node for binary node `i` (an inner node) and its subtree, appended to `nodes` with
/// its subtrees after it. The inner node of largest surface area (the one a ray most likely
/// enters) is replaced by its two children until eight slots are used or only leaves remain.
fn collapse(bins: &[Bin], i: u32, nodes: &mut Vec<WideNode>) -> Child {
    let mut slots: Vec<u32> = vec![i];
    while slots.len() < WIDTH {
        let open = slots
            .iter()
            .enumerate()
            .filter(|&(_, &k)| matches!(bins[k as usize].kind, BinKind::Inner(..)))
            .max_by(|a, b| {
                let area = |k: u32| bins[k as usize].bounds.area();
                area(*a.1).total_cmp(&area(*b.1))
            })
            .map(|(at, _)| at);
        let Some(open) = open else { break };
        let BinKind::Inner(l, r) = bins[slots[open] as usize].kind else {
            unreachable!()
        };
        slots.splice(open..open + 1, [l, r]);
    }
    let at = nodes.len();
    nodes.push(WideNode::EMPTY);
    let mut boxes = [Aabb::EMPTY; WIDTH];
    let mut children = [Child::EMPTY; WIDTH];
    for (s, &k) in slots.iter().enumerate() {
        let bin = &bins[k as usize];
        boxes[s] = bin.bounds;
        children[s] = match bin.kind {
            BinKind::Leaf(l) => l,
            BinKind::Inner(..) => collapse(bins, k, nodes),
        };
    }
    nodes[at] = WideNode::new(&boxes[..slots.len()], &children[..slots.len()]);
    Child::node(at as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kdtree::{KdBuildParams, Progress, build};

    fn soup(n: usize, seed: u32) -> Vec<[Vec3; 3]> {
        let mut s = seed;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1 << 24) as f32
        };
        (0..n)
            .map(|_| {
                let c = Vec3::new(rnd(), rnd(), rnd()) * 10.0;
                let a = Vec3::new(rnd(), rnd(), rnd()) * 0.5;
                let b = Vec3::new(rnd(), rnd(), rnd()) * 0.5;
                [c, c + a, c + b]
            })
            .collect()
    }

    /// Every leaf reachable from the root, with the box the walk sees for it (f64).
    fn leaves(w: &WideBvh) -> Vec<(Child, [f64; 3], [f64; 3])> {
        let mut out = Vec::new();
        let mut stack = vec![w.root];
        while let Some(c) = stack.pop() {
            if c.is_empty() {
                continue;
            }
            if !c.is_node() {
                out.push((c, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3]));
                continue;
            }
            let n = &w.nodes[c.word as usize];
            for s in 0..WIDTH {
                let k = n.child(s);
                if k.is_node() {
                    stack.push(k);
                } else if !k.is_empty() {
                    let (lo, hi) = n.child_bounds(s);
                    out.push((k, lo, hi));
                }
            }
        }
        out
    }

    #[test]
    fn leaves_hold_every_reference_once_in_boxes_that_hold_their_triangles() {
        let tris = soup(3000, 99);
        let mut kd = build(&tris, &KdBuildParams::default(), &Progress::new()).unwrap();
        let order = kd.renumber(tris.len()).unwrap();
        let corners: Vec<[Vec3; 3]> = order.iter().map(|&o| tris[o as usize]).collect();
        let mut before: Vec<u32> = Vec::new();
        for n in &kd.nodes {
            if n.is_leaf() {
                before.extend_from_slice(n.prims(&kd.refs));
            }
        }
        let w = WideBvh::build(&mut kd, &corners).unwrap();
        let mut after: Vec<u32> = Vec::new();
        for (leaf, lo, hi) in leaves(&w) {
            for &p in leaf.prims(&kd.refs) {
                after.push(p);
                // The triangle's part within its cells lies in the box, so its box and the leaf's
                // box overlap on every axis (the leaf box is clipped to the cell, the triangle's
                // box is not).
                let b = Aabb::from_points(&corners[p as usize]);
                for a in 0..3 {
                    assert!(lo[a] <= b.max[a] as f64 && b.min[a] as f64 <= hi[a]);
                }
            }
        }
        before.sort_unstable();
        after.sort_unstable();
        assert_eq!(before, after);
        // The kd leaves still hold the same triangles (reordered within each leaf only).
        let mut kd_after: Vec<u32> = Vec::new();
        for n in &kd.nodes {
            if n.is_leaf() {
                kd_after.extend_from_slice(n.prims(&kd.refs));
            }
        }
        kd_after.sort_unstable();
        assert_eq!(kd_after, after);
    }

    #[test]
    fn the_same_for_any_thread_count() {
        let tris = soup(4000, 7);
        let mut kd = build(&tris, &KdBuildParams::default(), &Progress::new()).unwrap();
        let order = kd.renumber(tris.len()).unwrap();
        let corners: Vec<[Vec3; 3]> = order.iter().map(|&o| tris[o as usize]).collect();
        let kd = kd;
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut kd = kd.clone();
            let w = pool.install(|| WideBvh::build(&mut kd, &corners)).unwrap();
            (w.nodes, w.root, kd.refs)
        };
        assert_eq!(on(1), on(3));
    }

    #[test]
    fn quantized_boxes_hold_the_boxes_they_stand_for() {
        let mut s = 5u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1 << 24) as f32
        };
        for scale in [1e-30f32, 1e-3, 1.0, 1e5, 3e30] {
            for offset in [0.0f32, 1e3, -1e7] {
                let boxes: Vec<Aabb> = (0..WIDTH)
                    .map(|_| {
                        let p = Vec3::new(rnd(), rnd(), rnd()) * scale + Vec3::splat(offset);
                        let q = p + Vec3::new(rnd(), rnd(), 0.0) * scale;
                        Aabb::from_points(&[p, q])
                    })
                    .collect();
                let n = WideNode::new(&boxes, &[Child::record(0); WIDTH]);
                for (k, b) in boxes.iter().enumerate() {
                    let (lo, hi) = n.child_bounds(k);
                    for a in 0..3 {
                        assert!(lo[a] <= b.min[a] as f64 && b.max[a] as f64 <= hi[a]);
                    }
                }
            }
        }
    }
}
