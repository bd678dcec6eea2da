//! The acceleration structures of a built scene and which path walks which: the SAH kd-tree
//! (the structure 16-ray packets walk, as in the paper) and, when the scene is built with it, the
//! wide BVH (single rays, and the rays of packets and streams traced one by one), built beside
//! it. Both index the same records, numbered in an order one of them picks.

use crate::error::{Result, try_vec};
use crate::kdtree::KdTree;
use crate::wide::{Built, WideBvh};

/// What the traversals walk.
#[derive(Clone, Debug)]
pub struct Structures {
    /// Walked by packets ([`crate::traverse::packet`]).
    pub kd: KdTree,
    /// Walked by single rays when the scene was built with it ([`crate::traverse::wide`]).
    pub wide: Option<WideBvh>,
}

/// The structures and the record order they index: `order[record] = triangle`.
pub struct Ordered {
    pub structures: Structures,
    pub order: Vec<u32>,
}

impl Structures {
    /// The structures over `kd` and, when built, the wide BVH, both over the same `triangles`
    /// triangles (in scene order). The records are numbered so that neighbouring
    /// triangles share cache lines: in the wide BVH's leaf order when there is one (its leaves
    /// are then runs of records), else in the kd-tree's walk order ([`KdTree::renumber`]).
    pub fn order(mut kd: KdTree, wide: Option<Built>, triangles: usize) -> Result<Ordered> {
        let Some(built) = wide else {
            let order = kd.renumber(triangles)?;
            return Ok(Ordered {
                structures: Structures { kd, wide: None },
                order,
            });
        };
        let mut new_of = try_vec::<u32>(built.order.len(), "triangle order")?;
        new_of.resize(built.order.len(), 0);
        for (new, &old) in built.order.iter().enumerate() {
            new_of[old as usize] = new as u32;
        }
        kd.remap(&new_of);
        Ok(Ordered {
            structures: Structures {
                kd,
                wide: Some(built.bvh),
            },
            order: built.order,
        })
    }

    pub fn bytes_nodes(&self) -> usize {
        self.kd.bytes_nodes() + self.wide.as_ref().map_or(0, WideBvh::bytes)
    }
}
