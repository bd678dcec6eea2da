//! The wide BVH single rays walk: a bounding volume hierarchy of 8-wide nodes over the scene's
//! triangles, built beside the kd-tree (which packets walk) over the same records.
//!
//! A kd-tree step decides one plane per dependent load; a single ray takes dozens of them, and
//! the kd leaves, sized for 16-ray packets, hold many triangles and reference most triangles
//! more than once. Here a binary SAH tree over the triangles' boxes (`binary.rs`) is collapsed, a
//! few levels at a time, into nodes of up to eight children whose boxes a ray tests at once.
//! Each triangle is in one leaf, and the records are numbered in leaf order, so a leaf is a run
//! of consecutive records: no reference list, and the triangles of a leaf share cache lines.
//! Each leaf starts a block of the records' storage ([`crate::kernels::Blocks`]), so that the
//! single-ray test loads a field of a leaf's records in lanes with one instruction.
//!
//! Every box is a triangle's hit box ([`hit_box`]): widened by a margin that covers where the hit
//! tests still report a hit. A ray whose test reports a hit on a triangle then enters the box of
//! that triangle's leaf at a distance no greater than the hit, so the walk finds every hit the
//! kernel reports.

mod binary;
pub mod node;
mod refit;

pub use binary::MAX_DEPTH;
pub use node::{Child, MAX_LEAF, WIDTH, WideNode};

use crate::error::{Result, try_vec};
use crate::geometry::Aabb;
#[cfg(doc)]
use crate::kernels::{Primitive, primitive::hit_box};
use binary::{At, Bin, BinKind, kind};
use glam::Vec3;

/// The wide nodes over a scene's records.
#[derive(Clone, Debug)]
pub struct WideBvh {
    /// Root first; children after their parent, depth first.
    pub nodes: Vec<WideNode>,
    /// A wide node, a leaf (a scene of a few triangles) or nothing (no triangle).
    pub root: Child,
}

/// A wide BVH and the record order its leaves assume: `order[record] = triangle`, or
/// [`PADDING`].
pub struct Built {
    pub bvh: WideBvh,
    pub order: Vec<u32>,
}

/// A record of [`Built::order`] that is no triangle: it fills up a leaf's last block (the leaves
/// start blocks of [`crate::kernels::Primitive::LEAF_BLOCK`] records). Its record carries this
/// as its ids.
pub const PADDING: u32 = u32::MAX;

/// Whether a record fills a leaf's last block and is no triangle: the record before it made
/// filler ([`crate::kernels::Primitive::filler`]), whose ids are [`PADDING`]. The single-ray leaf
/// test never reports it, the kd-tree does not reference it, a refit leaves it as it is, and no
/// listing of the records names it.
pub fn is_padding<P: crate::kernels::Primitive>(rec: &P) -> bool {
    rec.geom_id() == PADDING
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

    /// Builds the wide BVH over triangles `corners`, for a single-ray test of `block` records
    /// at once ([`Primitive::LEAF_BLOCK`]). Its leaves name records in the order it returns,
    /// which the records must then be put in; each leaf starts a block of `block` records,
    /// the order's [`PADDING`] filling the last block of a leaf where the leaf does not. The
    /// same for any thread count.
    pub fn build(corners: &[[Vec3; 3]], block: usize) -> Result<Built> {
        let Some(tree) = binary::build(corners, block)? else {
            return Ok(Built {
                bvh: WideBvh::EMPTY,
                order: Vec::new(),
            });
        };
        let bins = &tree.bins;
        let root = &bins[tree.root.bin as usize];
        // Counted first, so that the nodes are one allocation of their size, which `collapse`
        // fills without growing it.
        let count = match kind(bins, tree.root) {
            BinKind::Leaf(_) => 1,
            BinKind::Inner(..) => count_nodes(bins, tree.root),
        };
        let mut nodes = try_vec::<WideNode>(count, "wide BVH nodes")?;
        let root = match kind(bins, tree.root) {
            // A scene of one leaf still gets a node: every ray is tested against the scene's
            // box before any triangle, as the kd walks clip it to theirs. A ray far outside
            // (huge coordinates) can pass a hit test by overflow, and the paths must agree.
            BinKind::Leaf(l) => {
                nodes.push(WideNode::new(&[root.bounds], &[l]));
                Child::node(0)
            }
            BinKind::Inner(..) => collapse(bins, tree.root, &mut nodes),
        };
        debug_assert_eq!(nodes.len(), count);
        let order = if block > 1 {
            align_leaves(&mut nodes, &tree.order, block)?
        } else {
            tree.order
        };
        Ok(Built {
            bvh: WideBvh { nodes, root },
            order,
        })
    }
}

/// Where a leaf is: slot `slot` of node `node`.
struct LeafAt {
    first: u32,
    node: u32,
    slot: u8,
}

/// The leaves of `nodes` (runs of records that together are `0..order.len()`, each once) moved
/// to start blocks of `block` records, and the record order that follows: `order` with each
/// leaf's last block filled up by [`PADDING`].
fn align_leaves(nodes: &mut [WideNode], order: &[u32], block: usize) -> Result<Vec<u32>> {
    fn leaves_of(n: &WideNode) -> impl Iterator<Item = usize> + '_ {
        (0..WIDTH).filter(|&s| !n.child(s).is_node() && !n.child(s).is_empty())
    }
    let count: usize = nodes.iter().map(|n| leaves_of(n).count()).sum();
    let mut leaves = try_vec::<LeafAt>(count, "wide BVH leaves")?;
    for (i, n) in nodes.iter().enumerate() {
        leaves.extend(leaves_of(n).map(|s| LeafAt {
            first: n.word[s],
            node: i as u32,
            slot: s as u8,
        }));
    }
    leaves.sort_unstable_by_key(|l| l.first);
    let slots: usize = leaves
        .iter()
        .map(|l| {
            nodes[l.node as usize]
                .child(l.slot as usize)
                .records()
                .len()
        })
        .map(|len| len.next_multiple_of(block))
        .sum();
    let mut aligned = try_vec::<u32>(slots, "triangle order")?;
    for l in &leaves {
        let n = &mut nodes[l.node as usize];
        let records = n.child(l.slot as usize).records();
        n.word[l.slot as usize] = aligned.len() as u32;
        let padded = aligned.len() + records.len().next_multiple_of(block);
        aligned.extend_from_slice(&order[records]);
        aligned.resize(padded, PADDING);
    }
    debug_assert_eq!(
        aligned.iter().filter(|&&k| k != PADDING).count(),
        order.len()
    );
    Ok(aligned)
}

/// Subtrees of at most this many triangles left below a wide node's slots are made one leaf
/// (three blocks of four): a node of two or three such leaves costs its 256 bytes and a box test
/// where testing the leaves' triangles costs about as much (measured against 4 and 8; see the
/// README).
const SMALL_SUBTREE: usize = 12;

/// The binary nodes in the slots of the wide node for binary node `i` (an inner node), in
/// order: the first `.1` of `.0`. The inner node of largest surface area (the one a ray most
/// likely enters) is replaced by its two children until eight slots are used or only leaves
/// remain.
fn slots(bins: &[Bin], i: At) -> ([At; WIDTH], usize) {
    let mut slots = [i; WIDTH];
    let mut used = 1;
    while used < WIDTH {
        let open = slots[..used]
            .iter()
            .enumerate()
            .filter(|&(_, k)| !bins[k.bin as usize].is_leaf())
            .max_by(|a, b| {
                let area = |k: &At| bins[k.bin as usize].bounds.area();
                area(a.1).total_cmp(&area(b.1))
            })
            .map(|(at, _)| at);
        let Some(open) = open else { break };
        let BinKind::Inner(l, r) = kind(bins, slots[open]) else {
            unreachable!()
        };
        // The two children take their parent's slot, in order; the slots after it move up one.
        slots.copy_within(open + 1..used, open + 2);
        slots[open] = l;
        slots[open + 1] = r;
        used += 1;
    }
    (slots, used)
}

/// Whether a binary node in a slot is made a wide node of its own; else it is one leaf.
fn gets_node(bin: &Bin) -> bool {
    !bin.is_leaf() && bin.count() as usize > SMALL_SUBTREE
}

/// How many wide nodes [`collapse`] makes for binary node `i` (an inner node).
fn count_nodes(bins: &[Bin], i: At) -> usize {
    let (slots, used) = slots(bins, i);
    1 + slots[..used]
        .iter()
        .filter(|k| gets_node(&bins[k.bin as usize]))
        .map(|&k| count_nodes(bins, k))
        .sum::<usize>()
}

/// The wide node for binary node `i` (an inner node) and its subtree, appended to `nodes` with
/// its subtrees after it, within the room reserved for them ([`count_nodes`]).
fn collapse(bins: &[Bin], i: At, nodes: &mut Vec<WideNode>) -> Child {
    let (slots, used) = slots(bins, i);
    debug_assert!(nodes.len() < nodes.capacity());
    let at = nodes.len();
    nodes.push(WideNode::EMPTY);
    let mut boxes = [Aabb::EMPTY; WIDTH];
    let mut children = [Child::EMPTY; WIDTH];
    for (s, &k) in slots[..used].iter().enumerate() {
        let bin = &bins[k.bin as usize];
        boxes[s] = bin.bounds;
        children[s] = match kind(bins, k) {
            BinKind::Leaf(l) => l,
            _ if gets_node(bin) => collapse(bins, k, nodes),
            _ => Child::leaf(k.first, bin.count() as usize),
        };
    }
    nodes[at] = WideNode::new(&boxes[..used], &children[..used]);
    Child::node(at as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` random small triangles in a 10-wide cube (also for the refit's tests).
    pub(super) fn soup(n: usize, seed: u32) -> Vec<[Vec3; 3]> {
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

    /// Every record in exactly one leaf, whose box holds the triangle's box; the order a
    /// permutation of the triangles.
    fn check(tris: &[[Vec3; 3]]) -> Built {
        let built = WideBvh::build(tris, 1).unwrap();
        let mut seen = vec![false; tris.len()];
        for &o in &built.order {
            assert!(!std::mem::replace(&mut seen[o as usize], true));
        }
        assert_eq!(built.order.len(), tris.len());
        let mut records = vec![0u32; tris.len()];
        for (leaf, lo, hi) in leaves(&built.bvh) {
            for r in leaf.records() {
                records[r] += 1;
                let b = Aabb::from_points(&tris[built.order[r] as usize]);
                for a in 0..3 {
                    assert!(lo[a] <= b.min[a] as f64 && b.max[a] as f64 <= hi[a]);
                }
            }
        }
        assert!(records.iter().all(|&c| c == 1));
        built
    }

    #[test]
    fn leaves_hold_every_triangle_once_in_boxes_that_hold_it() {
        check(&soup(3000, 99));
        check(&soup(1, 3));
        // Coincident triangles: no centroid split exists, the median bounds the depth.
        let one = soup(1, 4)[0];
        let built = check(&vec![one; 5000]);
        assert!(built.bvh.nodes.len() < 5000);
        assert!(WideBvh::build(&[], 1).unwrap().bvh.root.is_empty());
    }

    /// With blocks of four, every leaf starts a block and the order holds each triangle once,
    /// its padding only where a leaf's last block is not full; the leaves are those of blocks of
    /// one moved, with the same records.
    #[test]
    fn leaves_start_blocks() {
        for tris in [soup(3000, 11), soup(5, 2), vec![soup(1, 4)[0]; 700]] {
            let built = WideBvh::build(&tris, 4).unwrap();
            let mut seen = vec![false; tris.len()];
            let mut slots = 0;
            for (leaf, lo, hi) in leaves(&built.bvh) {
                let r = leaf.records();
                assert_eq!(r.start % 4, 0);
                slots += r.len().next_multiple_of(4);
                for k in r.clone() {
                    let t = built.order[k] as usize;
                    assert!(!std::mem::replace(&mut seen[t], true));
                    let b = Aabb::from_points(&tris[t]);
                    for a in 0..3 {
                        assert!(lo[a] <= b.min[a] as f64 && b.max[a] as f64 <= hi[a]);
                    }
                }
                let pad = r.end..r.end.next_multiple_of(4);
                assert!(built.order[pad].iter().all(|&k| k == PADDING));
            }
            assert!(seen.iter().all(|&s| s));
            assert_eq!(built.order.len(), slots);
        }
    }

    #[test]
    fn the_same_for_any_thread_count() {
        let tris = soup(20000, 7);
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let b = pool.install(|| WideBvh::build(&tris, 4)).unwrap();
            (b.bvh.nodes, b.bvh.root, b.order)
        };
        assert_eq!(on(1), on(3));
    }

    #[test]
    fn node_boxes_are_the_boxes_they_stand_for() {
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
                let n = WideNode::new(&boxes, &[Child::leaf(0, 1); WIDTH]);
                for (k, b) in boxes.iter().enumerate() {
                    let (lo, hi) = n.child_bounds(k);
                    for a in 0..3 {
                        assert!(lo[a] == b.min[a] as f64 && b.max[a] as f64 == hi[a]);
                    }
                }
            }
        }
    }
}
