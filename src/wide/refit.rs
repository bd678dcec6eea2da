//! Refit: the wide BVH's boxes made again after the triangles moved, its shape kept (the same
//! nodes, slots and leaves, the same records in each leaf). Every box is the union of its
//! records' hit boxes again, so the walk finds every hit the kernel reports, as after a build;
//! only the boxes' tightness, and so the speed, depends on how far the triangles moved.
//!
//! The nodes are stored depth first ([`super::WideBvh::nodes`]): a node's subtree is the run of
//! nodes from it to the next sibling's, so subtrees are disjoint slices refit in parallel.

use super::{Child, WIDTH, WideBvh, WideNode};
use crate::geometry::Aabb;
use std::ops::Range;

/// Subtrees of at least this many nodes are refit beside their siblings (rayon tasks).
const PARALLEL_NODES: usize = 256;

impl WideBvh {
    /// Refits every node to the boxes of its leaves, `leaf_box(records)` giving the box of a
    /// leaf's records (their hit boxes' union, as the build took). Returns the root's box.
    pub fn refit<F>(&mut self, leaf_box: &F) -> Aabb
    where
        F: Fn(Range<usize>) -> Aabb + Sync,
    {
        let root = self.root;
        if root.is_empty() {
            return Aabb::EMPTY;
        }
        if !root.is_node() {
            return leaf_box(root.records());
        }
        let at = root.word as usize;
        refit_subtree(&mut self.nodes[at..], at, leaf_box)
    }
}

/// Refits `nodes[0]` (node `base` of the tree) and its subtree, which is the rest of `nodes`.
fn refit_subtree<F>(nodes: &mut [WideNode], base: usize, leaf_box: &F) -> Aabb
where
    F: Fn(Range<usize>) -> Aabb + Sync,
{
    let (node, below) = nodes.split_first_mut().expect("a subtree has its root");
    let mut children = [Child::EMPTY; WIDTH];
    let mut used = 0;
    for s in 0..WIDTH {
        let c = node.child(s);
        if !c.is_empty() {
            children[used] = c;
            used += 1;
        }
    }
    let mut boxes = [Aabb::EMPTY; WIDTH];
    let large = below.len() >= PARALLEL_NODES;
    let subtrees = split_subtrees(below, base + 1, &children[..used]);
    if large {
        rayon::scope(|scope| {
            for (b, (c, sub)) in boxes.iter_mut().zip(children[..used].iter().zip(subtrees)) {
                match sub {
                    Some(sub) if sub.nodes.len() >= PARALLEL_NODES => {
                        scope.spawn(move |_| *b = refit_subtree(sub.nodes, sub.base, leaf_box))
                    }
                    Some(sub) => *b = refit_subtree(sub.nodes, sub.base, leaf_box),
                    None => *b = leaf_box(c.records()),
                }
            }
        });
    } else {
        for (b, (c, sub)) in boxes.iter_mut().zip(children[..used].iter().zip(subtrees)) {
            *b = match sub {
                Some(sub) => refit_subtree(sub.nodes, sub.base, leaf_box),
                None => leaf_box(c.records()),
            };
        }
    }
    *node = WideNode::new(&boxes[..used], &children[..used]);
    boxes[..used].iter().fold(Aabb::EMPTY, |a, b| a.union(*b))
}

/// A child node's subtree: its nodes, the first being the child, numbered from `base`.
struct Subtree<'a> {
    nodes: &'a mut [WideNode],
    base: usize,
}

/// The subtrees of `children` (a node's used slots, in slot order) cut from `below`, the nodes
/// after their parent (numbered from `base`): a child node's subtree runs to the next child
/// node's first node. `None` for a leaf.
fn split_subtrees<'a>(
    mut below: &'a mut [WideNode],
    mut base: usize,
    children: &[Child],
) -> [Option<Subtree<'a>>; WIDTH] {
    let mut out: [Option<Subtree<'a>>; WIDTH] = Default::default();
    let mut nodes = children
        .iter()
        .enumerate()
        .filter(|(_, c)| c.is_node())
        .peekable();
    while let Some((s, c)) = nodes.next() {
        debug_assert_eq!(c.word as usize, base, "children are stored in slot order");
        let end = nodes
            .peek()
            .map_or(base + below.len(), |(_, next)| next.word as usize);
        let (mine, rest) = std::mem::take(&mut below).split_at_mut(end - base);
        out[s] = Some(Subtree { nodes: mine, base });
        below = rest;
        base = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::tests::soup;
    use super::*;
    use crate::kernels::primitive::hit_box;
    use glam::Vec3;

    /// The boxes of `records` of `tris` (numbered in `order`), as the build takes them.
    fn boxes_of<'a>(
        tris: &'a [[Vec3; 3]],
        order: &'a [u32],
    ) -> impl Fn(Range<usize>) -> Aabb + Sync + 'a {
        move |r: Range<usize>| {
            order[r]
                .iter()
                .fold(Aabb::EMPTY, |a, &k| a.union(hit_box(&tris[k as usize])))
        }
    }

    #[test]
    fn a_refit_of_unmoved_triangles_is_the_build() {
        for n in [1, 7, 300, 20_000] {
            let tris = soup(n, n as u32);
            let built = WideBvh::build(&tris, 4).unwrap();
            let mut refit = built.bvh.clone();
            let root = refit.refit(&boxes_of(&tris, &built.order));
            assert_eq!(refit.nodes, built.bvh.nodes, "{n} triangles");
            let all = tris.iter().fold(Aabb::EMPTY, |a, t| a.union(hit_box(t)));
            assert_eq!((root.min, root.max), (all.min, all.max));
        }
        assert!(WideBvh::EMPTY.clone().refit(&|_| unreachable!()).is_empty());
    }

    #[test]
    fn refit_boxes_hold_the_moved_triangles() {
        let tris = soup(20_000, 3);
        let built = WideBvh::build(&tris, 4).unwrap();
        assert!(
            built.bvh.nodes.len() > 2 * PARALLEL_NODES,
            "the parallel path runs"
        );
        // Every triangle moved far: the first half one way, the rest the other.
        let moved: Vec<[Vec3; 3]> = tris
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let d = Vec3::new(if i % 2 == 0 { 3.0 } else { -2.0 }, 0.5, 0.0);
                t.map(|p| p + d * (i as f32 / 20_000.0))
            })
            .collect();
        let mut bvh = built.bvh.clone();
        bvh.refit(&boxes_of(&moved, &built.order));
        let mut stack = vec![bvh.root];
        let mut seen = 0;
        while let Some(c) = stack.pop() {
            let n = &bvh.nodes[c.word as usize];
            for s in 0..WIDTH {
                let k = n.child(s);
                if k.is_node() {
                    stack.push(k);
                }
                if k.is_node() || k.is_empty() {
                    continue;
                }
                let (lo, hi) = n.child_bounds(s);
                for r in k.records() {
                    seen += 1;
                    let b = hit_box(&moved[built.order[r] as usize]);
                    for a in 0..3 {
                        assert!(lo[a] <= b.min[a] as f64 && b.max[a] as f64 <= hi[a]);
                    }
                }
            }
        }
        assert_eq!(seen, moved.len());
    }
}
