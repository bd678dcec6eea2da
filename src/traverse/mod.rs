//! kd-tree traversal: single rays here, 16-ray packets and streams in their own modules.

pub mod single;
