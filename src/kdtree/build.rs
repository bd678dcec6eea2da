//! kd-tree build. PLACEHOLDER: spatial-median split on triangle boxes, to be replaced by the
//! O(N log N) SAH build of Wald and Havran 2006.

use super::{KdNode, KdTree, MAX_DEPTH_LIMIT, Progress};
use crate::error::Result;
use crate::geometry::Aabb;
use glam::Vec3;

/// Cost model and limits of the build (the C ABI's `KdrBuildOptions` fields).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KdBuildParams {
    /// Cost of one traversal step, relative to `intersection_cost`.
    pub traversal_cost: f32,
    /// Cost of one ray/triangle test.
    pub intersection_cost: f32,
    /// Fraction by which a split that cuts off empty space is made cheaper (0 = none).
    pub empty_bonus: f32,
    /// Deepest leaf (at most [`MAX_DEPTH_LIMIT`]).
    pub max_depth: u32,
    /// A node holding more triangles than this is split even where the cost model would stop.
    pub max_leaf_size: u32,
}

impl KdBuildParams {
    /// Default depth limit for `n` triangles: `8 + 1.3 log2 n`, the usual rule of thumb.
    pub fn default_max_depth(n: usize) -> u32 {
        let d = 8.0 + 1.3 * (n.max(1) as f32).log2();
        (d.round() as u32).min(MAX_DEPTH_LIMIT)
    }
}

impl Default for KdBuildParams {
    fn default() -> Self {
        KdBuildParams {
            traversal_cost: 1.0,
            intersection_cost: 1.5,
            empty_bonus: 0.8,
            max_depth: 0,
            max_leaf_size: 32,
        }
    }
}

/// Builds a kd-tree over `tris` (all valid); leaves reference them by index.
pub fn build(tris: &[[Vec3; 3]], params: &KdBuildParams, progress: &Progress) -> Result<KdTree> {
    if tris.is_empty() {
        progress.report(1.0);
        return Ok(KdTree::empty());
    }
    let boxes: Vec<Aabb> = tris.iter().map(|t| Aabb::from_points(t)).collect();
    let bounds = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
    let max_depth = if params.max_depth == 0 {
        KdBuildParams::default_max_depth(tris.len())
    } else {
        params.max_depth.min(MAX_DEPTH_LIMIT)
    };
    let mut tree = KdTree {
        nodes: vec![KdNode::leaf(0, 0)],
        refs: Vec::new(),
        bounds,
        max_depth: 0,
        leaves: 0,
        references: 0,
        sah_cost: 0.0,
    };
    let all: Vec<u32> = (0..tris.len() as u32).collect();
    rec(&mut tree, &boxes, 0, bounds, all, 0, max_depth);
    progress.report(1.0);
    Ok(tree)
}

fn rec(
    t: &mut KdTree,
    boxes: &[Aabb],
    node: usize,
    vox: Aabb,
    prims: Vec<u32>,
    depth: u32,
    maxd: u32,
) {
    t.max_depth = t.max_depth.max(depth);
    let axis = vox.extent().max_position();
    let split = 0.5 * (vox.min[axis] + vox.max[axis]);
    let left: Vec<u32> = prims
        .iter()
        .copied()
        .filter(|&p| boxes[p as usize].min[axis] <= split)
        .collect();
    let right: Vec<u32> = prims
        .iter()
        .copied()
        .filter(|&p| boxes[p as usize].max[axis] >= split)
        .collect();
    if prims.len() <= 4
        || depth >= maxd
        || (left.len() == prims.len() && right.len() == prims.len())
    {
        t.leaves += 1;
        t.references += prims.len() as u64;
        t.nodes[node] = match prims.len() {
            1 => KdNode::leaf(1, prims[0]),
            n => {
                let first = t.refs.len() as u32;
                t.refs.extend_from_slice(&prims);
                KdNode::leaf(n as u32, first)
            }
        };
        return;
    }
    let c = t.nodes.len();
    t.nodes.push(KdNode::leaf(0, 0));
    t.nodes.push(KdNode::leaf(0, 0));
    t.nodes[node] = KdNode::inner(axis, split, c as u32);
    let (mut lv, mut rv) = (vox, vox);
    lv.max[axis] = split;
    rv.min[axis] = split;
    rec(t, boxes, c, lv, left, depth + 1, maxd);
    rec(t, boxes, c + 1, rv, right, depth + 1, maxd);
}
