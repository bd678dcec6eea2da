//! Streams: runs of up to 16 consecutive rays that share direction signs and point roughly the
//! same way are traced as one packet; whatever does not fit a run of at least
//! [`MIN_PACKET_RAYS`] goes as single rays. Invalid rays never break a run (they are inactive
//! lanes, reported as misses), and every ray gets the hit the single-ray path would give, in
//! any order.

use super::hooks::Hooks;
use super::packet::{self, Opts};
use crate::accel::Structures;
use crate::kernels::{NO_HIT, Primitive};
use crate::ray::{Ray, RayPacket16};

use super::KernelHit;

/// Shorter runs are traced as single rays: a packet's fixed costs outweigh its sharing below
/// this (the same threshold as mixed-sign packets use, `packet::DEFAULT_MIXED_MIN_LANES`).
pub const MIN_PACKET_RAYS: usize = 4;

/// Rays join a run while the cosine of their angle to the run's first valid ray is at least this:
/// wider packets visit many nodes only a few lanes need.
pub const MIN_COS: f32 = 0.8;

fn octant(d: &[f32; 3]) -> u32 {
    (d[0].to_bits() >> 31) | (d[1].to_bits() >> 31) << 1 | (d[2].to_bits() >> 31) << 2
}

fn unit(d: &[f32; 3]) -> [f32; 3] {
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [d[0] / l, d[1] / l, d[2] / l]
}

/// What [`gather`] makes of the stream, piece by piece.
enum Run<'a> {
    /// The valid rays `lanes` (bit i = `rays[start + i]`) of a run, copied into `packet`.
    Packet {
        start: usize,
        lanes: u32,
        packet: &'a RayPacket16,
    },
    /// `rays[i]`, alone (possibly invalid).
    Single(usize),
}

/// Splits `rays` into runs worth a packet and single rays.
#[inline]
fn gather(rays: &[Ray], mut f: impl FnMut(Run)) {
    let mut i = 0;
    let mut buf = RayPacket16::default();
    while i < rays.len() {
        let mut lanes = 0u32;
        let mut lead: Option<(u32, [f32; 3])> = None;
        let mut n = 0;
        while n < 16 && i + n < rays.len() {
            let r = &rays[i + n];
            if r.is_valid() {
                let (o, u) = (octant(&r.dir), unit(&r.dir));
                match lead {
                    None => lead = Some((o, u)),
                    Some((lo, lu)) => {
                        let cos = lu[0] * u[0] + lu[1] * u[1] + lu[2] * u[2];
                        if o != lo || cos < MIN_COS || cos.is_nan() {
                            break;
                        }
                    }
                }
                lanes |= 1 << n;
            }
            n += 1;
        }
        if lanes.count_ones() as usize >= MIN_PACKET_RAYS {
            for k in 0..n {
                buf.set(k, &rays[i + k]);
            }
            f(Run::Packet {
                start: i,
                lanes,
                packet: &buf,
            });
            // Invalid rays of the run are misses.
            for k in (0..n).filter(|&k| lanes & (1 << k) == 0) {
                f(Run::Single(i + k));
            }
        } else {
            (i..i + n).for_each(|k| f(Run::Single(k)));
        }
        i += n;
    }
}

/// Closest hits: `emit(i, hit)` once for every ray `i`, with `(t, u, v, record index)`. `hooks`
/// are asked before each hit is taken, ray `i` numbered `i`.
pub fn intersect<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &[P],
    rays: &[Ray],
    opts: Opts<'_>,
    hooks: H,
    emit: &mut dyn FnMut(usize, Option<KernelHit>),
) {
    gather(rays, |run| match run {
        Run::Packet {
            start,
            lanes,
            packet,
        } => {
            let mut h = packet::PacketHits::default();
            packet::intersect16(s, tris, packet, lanes, opts, hooks.based(start), &mut h);
            let mut b = lanes;
            while b != 0 {
                let k = b.trailing_zeros() as usize;
                b &= b - 1;
                let hit = (h.id[k] != NO_HIT).then_some((h.t[k], h.u[k], h.v[k], h.id[k]));
                emit(start + k, hit);
            }
        }
        Run::Single(i) => {
            let hit = super::trace1::<P, H, false>(s, tris, &rays[i], &opts.cx, hooks.based(i));
            emit(i, hit);
        }
    });
}

/// Occlusion: `emit(i, blocked)` once for every ray `i`; `hooks` as for [`intersect`].
pub fn occluded<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &[P],
    rays: &[Ray],
    opts: Opts<'_>,
    hooks: H,
    emit: &mut dyn FnMut(usize, bool),
) {
    gather(rays, |run| match run {
        Run::Packet {
            start,
            lanes,
            packet,
        } => {
            let blocked = packet::occluded16(s, tris, packet, lanes, opts, hooks.based(start));
            let mut b = lanes;
            while b != 0 {
                let k = b.trailing_zeros() as usize;
                b &= b - 1;
                emit(start + k, blocked & (1 << k) != 0);
            }
        }
        Run::Single(i) => {
            let blocked = super::trace1::<P, H, true>(s, tris, &rays[i], &opts.cx, hooks.based(i));
            emit(i, blocked.is_some());
        }
    });
}
