//! The kd-tree: compact nodes, the SAH build, and its figures.

mod binned;
pub mod build;
mod clip;
mod event;
pub mod node;

pub use binned::build_fast;
pub use build::{DEFAULT_REFERENCE_BUDGET, KdBuildParams, build};
pub use node::KdNode;

use crate::geometry::Aabb;

/// A built kd-tree over the scene's TriAccel records (referenced by index).
#[derive(Clone, Debug)]
pub struct KdTree {
    /// Root at index 0.
    pub nodes: Vec<KdNode>,
    /// Triangle slots of the leaves with more than one triangle.
    pub refs: Vec<u32>,
    /// Box of every valid triangle; rays are clipped to it first.
    pub bounds: Aabb,
    pub max_depth: u32,
    pub leaves: u64,
    /// Triangle references in leaves (one-triangle leaves included).
    pub references: u64,
    /// SAH cost of the tree, in the build's cost units, relative to the root box.
    pub sah_cost: f32,
}

impl KdTree {
    /// A tree that contains nothing (a scene with no valid triangle).
    pub fn empty() -> KdTree {
        KdTree {
            nodes: vec![KdNode::leaf(0, 0)],
            refs: Vec::new(),
            bounds: Aabb::EMPTY,
            max_depth: 0,
            leaves: 1,
            references: 0,
            sah_cost: 0.0,
        }
    }

    pub fn bytes_nodes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<KdNode>()
    }

    pub fn bytes_references(&self) -> usize {
        self.refs.capacity() * 4
    }
}

/// Deepest stack a traversal needs: the build never goes deeper than this.
pub const MAX_DEPTH_LIMIT: u32 = 64;

/// Build progress, shared between the building threads and the thread that reports it:
/// a fraction in [0, 1] that only grows.
#[derive(Debug, Default)]
pub struct Progress(std::sync::atomic::AtomicU32);

impl Progress {
    pub fn new() -> Progress {
        Progress::default()
    }

    /// Raises the fraction to `f` (never lowers it); callable from any thread.
    pub fn report(&self, f: f32) {
        let f = f.clamp(0.0, 1.0);
        // Non-negative floats order like their bit patterns.
        self.0
            .fetch_max(f.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }

    pub fn get(&self) -> f32 {
        f32::from_bits(self.0.load(std::sync::atomic::Ordering::Relaxed))
    }
}

impl KdTree {
    /// Renumbers the triangles of a tree over `n` of them in the order a depth-first walk
    /// (below child first) first meets them, and returns that order: `order[new] = old`, for
    /// the caller to put its records in. Triangles no leaf holds (none, in a tree from
    /// [`build()`]) go last, in their old order.
    ///
    /// Why: the build takes triangles in scene order, which for a scanned mesh like Bunny is
    /// far from spatial. A packet's leaves then read records scattered over megabytes, and the
    /// first load of each record was the most expensive instruction of the packet traversal.
    /// In walk order the triangles of a leaf, and of neighbouring leaves, share cache lines.
    pub fn renumber(&mut self, n: usize) -> crate::error::Result<Vec<u32>> {
        const UNSEEN: u32 = u32::MAX;
        let mut new_of = crate::error::try_vec::<u32>(n, "triangle order")?;
        new_of.resize(n, UNSEEN);
        let mut order = crate::error::try_vec::<u32>(n, "triangle order")?;
        let mut number = |old: u32, order: &mut Vec<u32>| -> u32 {
            let slot = &mut new_of[old as usize];
            if *slot == UNSEEN {
                *slot = order.len() as u32;
                order.push(old);
            }
            *slot
        };
        // The depth bound of the build keeps this stack small and fixed.
        let mut stack = [0u32; 2 * MAX_DEPTH_LIMIT as usize + 2];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let i = stack[sp] as usize;
            let nd = self.nodes[i];
            if !nd.is_leaf() {
                // Above child pushed first: the below child's subtree is numbered first.
                stack[sp] = nd.first_child() as u32 + 1;
                stack[sp + 1] = nd.first_child() as u32;
                sp += 2;
            } else if nd.count() == 1 {
                let new = number(nd.first_ref() as u32, &mut order);
                self.nodes[i] = KdNode::leaf(1, new);
            } else if nd.count() >= 2 {
                let at = nd.first_ref();
                for r in &mut self.refs[at..at + nd.count()] {
                    *r = number(*r, &mut order);
                }
            }
        }
        for old in 0..n as u32 {
            number(old, &mut order);
        }
        Ok(order)
    }
}

impl KdTree {
    /// Renumbers the triangles the leaves reference: old index `i` becomes `new_of[i]`. For a
    /// record order another structure chose (the wide BVH's leaf order).
    pub fn remap(&mut self, new_of: &[u32]) {
        for i in 0..self.nodes.len() {
            let nd = self.nodes[i];
            if !nd.is_leaf() {
                continue;
            }
            if nd.count() == 1 {
                self.nodes[i] = KdNode::leaf(1, new_of[nd.first_ref()]);
            } else {
                let at = nd.first_ref();
                for r in &mut self.refs[at..at + nd.count()] {
                    *r = new_of[*r as usize];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Leaves' triangle lists, depth first (below child first), as `(node, prims)`.
    fn leaves(t: &KdTree) -> Vec<(usize, Vec<u32>)> {
        let mut out = Vec::new();
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let n = t.nodes[i];
            if n.is_leaf() {
                out.push((i, n.prims(&t.refs).to_vec()));
            } else {
                stack.push(n.first_child() + 1);
                stack.push(n.first_child());
            }
        }
        out
    }

    #[test]
    fn renumber_is_a_permutation_in_walk_order_and_keeps_every_leaf() {
        // Triangles in a scrambled order, so that walk order differs from scene order.
        let mut tris = Vec::new();
        let mut s = 12345u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1 << 24) as f32
        };
        for _ in 0..2000 {
            let c = Vec3::new(rnd(), rnd(), rnd()) * 10.0;
            let a = Vec3::new(rnd(), rnd(), rnd()) * 0.3;
            let b = Vec3::new(rnd(), rnd(), rnd()) * 0.3;
            tris.push([c, c + a, c + b]);
        }
        let old = build(&tris, &KdBuildParams::default(), &Progress::new()).unwrap();
        let mut new = old.clone();
        let order = new.renumber(tris.len()).unwrap();
        // A permutation of the triangle indices...
        let mut seen = vec![false; tris.len()];
        for &o in &order {
            assert!(!std::mem::replace(&mut seen[o as usize], true));
        }
        assert_eq!(order.len(), tris.len());
        // ...that maps every leaf's list onto the new one, in the same nodes...
        let (lo, ln) = (leaves(&old), leaves(&new));
        assert_eq!(lo.len(), ln.len());
        let mut next = 0u32;
        for ((io, po), (in_, pn)) in lo.iter().zip(&ln) {
            assert_eq!(io, in_);
            let back: Vec<u32> = pn.iter().map(|&p| order[p as usize]).collect();
            assert_eq!(&back, po);
            // ...numbered in the order the walk first meets them.
            for &p in pn {
                assert!(p <= next, "triangle {p} numbered before it was met");
                next = next.max(p + 1);
            }
        }
        // The rest of the tree is untouched.
        for (a, b) in old.nodes.iter().zip(&new.nodes) {
            assert_eq!(a.is_leaf(), b.is_leaf());
            if !a.is_leaf() {
                assert_eq!(a, b);
            }
        }
    }
}
