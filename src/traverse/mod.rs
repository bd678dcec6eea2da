//! kd-tree traversal: single rays, 16-ray packets, and streams that gather rays into packets.

pub mod packet;
pub mod single;
pub mod stats;
pub mod stream;
