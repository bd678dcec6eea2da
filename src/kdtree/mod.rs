//! The kd-tree: compact nodes, the SAH build, and its figures.

pub mod build;
mod clip;
mod event;
pub mod node;

pub use build::{KdBuildParams, build};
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
