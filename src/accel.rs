//! The acceleration structures of a built scene and which path walks which: the SAH kd-tree
//! (the build, and the structure 16-ray packets walk, as in the paper) and, when the scene is
//! built with it, the wide BVH derived from it (single rays, and the rays of packets and streams
//! traced one by one). Both index the same records; the wide BVH's leaves are ranges of the
//! kd-tree's references.

use crate::error::Result;
use crate::kdtree::KdTree;
use crate::wide::WideBvh;
use glam::Vec3;

/// What the traversals walk.
#[derive(Clone, Debug)]
pub struct Structures {
    /// Walked by packets ([`crate::traverse::packet`]); its leaves hold the triangle lists.
    pub kd: KdTree,
    /// Walked by single rays when the scene was built with it ([`crate::traverse::wide`]).
    pub wide: Option<WideBvh>,
}

impl Structures {
    /// The structures over `kd`, whose leaves index triangles with corners `corners` (in record
    /// order): with `wide`, the wide BVH derived from it, which reorders the references within
    /// each of `kd`'s leaves (see [`WideBvh::build`]).
    pub fn new(mut kd: KdTree, corners: &[[Vec3; 3]], wide: bool) -> Result<Structures> {
        let wide = if wide {
            Some(WideBvh::build(&mut kd, corners)?)
        } else {
            None
        };
        Ok(Structures { kd, wide })
    }

    pub fn bytes_nodes(&self) -> usize {
        self.kd.bytes_nodes() + self.wide.as_ref().map_or(0, WideBvh::bytes)
    }
}
