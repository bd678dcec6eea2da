//! The acceleration structures of a built scene and which path walks which: the SAH kd-tree
//! (the structure 16-ray packets walk, as in the paper) and, when the scene is built with it, the
//! wide BVH (single rays, and the rays of packets and streams traced one by one), built beside
//! it. Both index the same records, numbered in an order one of them picks.

use crate::error::{Result, try_vec};
use crate::geometry::Aabb;
use crate::kdtree::KdTree;
use crate::wide::{Built, PADDING, WideBvh};

/// What the traversals walk: at least one of the two structures
/// ([`crate::BuildOptions::structures`]).
#[derive(Clone, Debug)]
pub struct Structures {
    /// Walked by packets ([`crate::traverse::packet`]), and by single rays without a wide BVH.
    pub kd: Option<KdTree>,
    /// Walked by single rays ([`crate::traverse::wide`]), and by packets' lanes without a
    /// kd-tree.
    pub wide: Option<WideBvh>,
    /// The union of the triangles' hit boxes, whichever structures there are: the box the hit
    /// tests bound their rounding by ([`crate::kernels::Context::bounds`]), so that a scene
    /// with either structure, or both, gives the same hits.
    pub bounds: Aabb,
}

/// The structures and the record order they index: `order[record] = triangle`.
pub struct Ordered {
    pub structures: Structures,
    pub order: Vec<u32>,
}

impl Structures {
    /// The structures over the `triangles` triangles (in scene order) of box `bounds`. The
    /// records are numbered so that neighbouring triangles share cache lines: in the wide BVH's
    /// leaf order when there is one (its leaves are then runs of records, with the padding of
    /// its order, [`PADDING`]), else in the kd-tree's walk order ([`KdTree::renumber`]).
    pub fn order(
        kd: Option<KdTree>,
        wide: Option<Built>,
        bounds: Aabb,
        triangles: usize,
    ) -> Result<Ordered> {
        let Some(built) = wide else {
            let mut kd = kd.unwrap_or_else(KdTree::empty);
            let order = kd.renumber(triangles)?;
            return Ok(Ordered {
                structures: Structures {
                    kd: Some(kd),
                    wide: None,
                    bounds,
                },
                order,
            });
        };
        let kd = match kd {
            Some(mut kd) => {
                let mut new_of = try_vec::<u32>(triangles, "triangle order")?;
                new_of.resize(triangles, 0);
                for (new, &old) in built.order.iter().enumerate() {
                    if old != PADDING {
                        new_of[old as usize] = new as u32;
                    }
                }
                kd.remap(&new_of);
                Some(kd)
            }
            None => None,
        };
        Ok(Ordered {
            structures: Structures {
                kd,
                wide: Some(built.bvh),
                bounds,
            },
            order: built.order,
        })
    }

    /// Bytes of the kd-tree's nodes and references.
    pub fn bytes_kd_tree(&self) -> usize {
        self.kd
            .as_ref()
            .map_or(0, |kd| kd.bytes_nodes() + kd.bytes_references())
    }

    /// Bytes of the wide BVH's nodes.
    pub fn bytes_wide_bvh(&self) -> usize {
        self.wide.as_ref().map_or(0, WideBvh::bytes)
    }

    pub fn bytes_nodes(&self) -> usize {
        self.kd.as_ref().map_or(0, KdTree::bytes_nodes) + self.bytes_wide_bvh()
    }
}
