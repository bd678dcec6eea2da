//! Trace statistics for measurement (cargo feature `stats`): per-thread counters of packets,
//! packet-triangle tests and the tests inverse mailboxing saved, and of single-ray walks. Without the feature every
//! counter is a no-op the optimiser removes, and [`take`] returns zeros.

/// Counts since the last [`take`] on this thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceStats {
    /// 16-ray packets traced (octant sub-packets count one each).
    pub packets: u64,
    /// Rays of packet calls traced one by one instead (mixed signs, invalid lanes excepted).
    pub packet_rays_single: u64,
    /// Kernel calls of whole packets against one triangle (all register groups together).
    pub packet_tests: u64,
    /// Packet-triangle tests skipped because the triangle was in the mailbox.
    pub mailbox_skips: u64,
    /// Inner nodes and leaves visited by packets.
    pub packet_nodes: u64,
    /// Single-ray walks: single-ray calls whose ray meets the scene's box, and the rays of
    /// packets and streams traced one by one.
    pub single_rays: u64,
    /// Inner nodes and leaves visited by single rays.
    pub single_nodes: u64,
    /// Leaves visited by single rays.
    pub single_leaves: u64,
    /// Ray-triangle tests of single rays.
    pub single_tests: u64,
    /// Lanes of either path decided from a triangle's corners, within the rounding bound of an
    /// edge (`kernels::edge`).
    pub edge_decisions: u64,
}

/// Whether the counters are compiled in.
pub const ENABLED: bool = cfg!(feature = "stats");

#[cfg(feature = "stats")]
mod imp {
    use super::TraceStats;
    use std::cell::Cell;

    thread_local! {
        pub static STATS: Cell<TraceStats> = const { Cell::new(TraceStats {
            packets: 0, packet_rays_single: 0, packet_tests: 0, mailbox_skips: 0, packet_nodes: 0,
            single_rays: 0, single_nodes: 0, single_leaves: 0, single_tests: 0, edge_decisions: 0,
        }) };
    }

    #[inline]
    pub fn bump(f: impl FnOnce(&mut TraceStats)) {
        STATS.with(|c| {
            let mut s = c.get();
            f(&mut s);
            c.set(s);
        });
    }
}

/// Adds to this thread's counters (compiled out without the `stats` feature).
#[inline(always)]
pub(crate) fn bump(f: impl FnOnce(&mut TraceStats)) {
    #[cfg(feature = "stats")]
    imp::bump(f);
    #[cfg(not(feature = "stats"))]
    let _ = f;
}

/// This thread's counters since the last call; resets them.
pub fn take() -> TraceStats {
    #[cfg(feature = "stats")]
    {
        imp::STATS.with(|c| c.replace(TraceStats::default()))
    }
    #[cfg(not(feature = "stats"))]
    {
        TraceStats::default()
    }
}
