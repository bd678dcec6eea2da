//! Streams: runs of up to 16 consecutive rays that share direction signs and point roughly the
//! same way are traced as one packet; whatever does not fit a run of at least
//! [`MIN_PACKET_RAYS`] goes as single rays, and a ray whose successor has other direction signs
//! goes alone at once. Invalid rays do not end a run (they are inactive lanes, reported as
//! misses), and every ray gets the hit the single-ray path would give, in any order.

use super::hooks::Hooks;
use super::packet::{self, Opts};
use crate::accel::Structures;
use crate::kernels::{Blocks, NO_HIT, Primitive};
use crate::ray::{Ray, RayPacket16};

use super::KernelHit;

/// Shorter runs are traced as single rays: a packet's fixed costs outweigh its sharing below
/// this (the same threshold as mixed-sign packets use, `packet::DEFAULT_MIXED_MIN_LANES`).
pub const MIN_PACKET_RAYS: usize = 4;

/// Rays join a run while the cosine of their angle to the run's first valid ray is at least this:
/// wider packets visit many nodes only a few lanes need.
pub const MIN_COS: f32 = 0.8;

/// The signs of a direction's components, x in bit 0.
#[inline(always)]
fn octant(d: &[f32; 3]) -> u32 {
    (d[0].to_bits() >> 31) | (d[1].to_bits() >> 31) << 1 | (d[2].to_bits() >> 31) << 2
}

/// A run's first valid ray, which the others are compared with: its direction signs (x in
/// bit 0) and its direction, in double precision with its squared length.
#[derive(Clone, Copy)]
struct Lead {
    octant: u32,
    dir: [f64; 3],
    len2: f64,
}

impl Lead {
    fn of(d: &[f32; 3]) -> Lead {
        let dir = d.map(f64::from);
        Lead {
            octant: octant(d),
            dir,
            len2: dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2],
        }
    }

    /// Whether a valid ray of direction `d` joins the run: the same signs, and the cosine of
    /// the angle between at least [`MIN_COS`]. Compared squared, without a root or a division
    /// (a ray of the same signs is never more than a right angle away); in double precision,
    /// where the squares of the ray domain's components neither overflow nor lose bits.
    #[inline(always)]
    fn joins(&self, d: &[f32; 3]) -> bool {
        if octant(d) != self.octant {
            return false;
        }
        let d = d.map(f64::from);
        let dot = self.dir[0] * d[0] + self.dir[1] * d[1] + self.dir[2] * d[2];
        let len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let min = f64::from(MIN_COS);
        dot * dot >= min * min * self.len2 * len2
    }
}

/// A run [`gather`] found: how many consecutive rays it takes, and which of them are valid
/// (bit i = its ray i).
struct Run {
    len: usize,
    lanes: u32,
}

/// The run that starts at `rays[0]` (not empty): up to 16 rays, the valid ones joining while
/// they point the way its first valid ray does ([`Lead::joins`]), the invalid ones always.
fn run_from(rays: &[Ray]) -> Run {
    let mut run = Run { len: 0, lanes: 0 };
    let mut lead: Option<Lead> = None;
    for r in rays.iter().take(16) {
        if r.is_valid() {
            match &lead {
                None => lead = Some(Lead::of(&r.dir)),
                Some(l) if !l.joins(&r.dir) => break,
                Some(_) => {}
            }
            run.lanes |= 1 << run.len;
        }
        run.len += 1;
    }
    run
}

/// Splits `rays` into runs worth a packet and single rays. Each run goes to `packet` (its
/// first ray's index, its valid rays as lane bits, and the rays in a packet) or each of its
/// rays to `single`, with `state`, which both may change. A ray whose successor's direction
/// has other signs goes alone at once, without the run's bookkeeping: a path tracer's streams
/// are mostly such rays.
#[inline(always)]
fn gather<S: ?Sized>(
    rays: &[Ray],
    state: &mut S,
    packet: impl Fn(&mut S, usize, u32, &RayPacket16),
    single: impl Fn(&mut S, usize),
) {
    let mut buf = RayPacket16::default();
    let mut i = 0;
    while i < rays.len() {
        let signs = octant(&rays[i].dir);
        if rays
            .get(i + 1)
            .is_none_or(|next| octant(&next.dir) != signs)
        {
            single(state, i);
            i += 1;
            continue;
        }
        let run = run_from(&rays[i..]);
        if run.lanes.count_ones() as usize >= MIN_PACKET_RAYS {
            for (k, r) in rays[i..i + run.len].iter().enumerate() {
                buf.set(k, r);
            }
            packet(state, i, run.lanes, &buf);
            // Invalid rays of the run are misses.
            for k in (0..run.len).filter(|&k| run.lanes & (1 << k) == 0) {
                single(state, i + k);
            }
        } else {
            (i..i + run.len).for_each(|k| single(state, k));
        }
        i += run.len;
    }
}

/// Closest hits: `emit(i, hit)` once for every ray `i`, with `(t, u, v, record index)`. `hooks`
/// are asked before each hit is taken, ray `i` numbered `i`.
pub fn intersect<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &[Ray],
    opts: Opts<'_>,
    hooks: H,
    emit: &mut impl FnMut(usize, Option<KernelHit>),
) {
    gather(
        rays,
        emit,
        |emit, start, lanes, packet| {
            let mut h = packet::PacketHits::default();
            packet::intersect16(s, tris, packet, lanes, opts, hooks.based(start), &mut h);
            let mut b = lanes;
            while b != 0 {
                let k = b.trailing_zeros() as usize;
                b &= b - 1;
                let hit = (h.id[k] != NO_HIT).then_some((h.t[k], h.u[k], h.v[k], h.id[k]));
                emit(start + k, hit);
            }
        },
        |emit, i| {
            let hit = super::trace1::<P, H, false>(s, tris, &rays[i], &opts.cx, hooks.based(i));
            emit(i, hit);
        },
    );
}

/// Occlusion: `emit(i, blocked)` once for every ray `i`; `hooks` as for [`intersect`].
pub fn occluded<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &[Ray],
    opts: Opts<'_>,
    hooks: H,
    emit: &mut impl FnMut(usize, bool),
) {
    gather(
        rays,
        emit,
        |emit, start, lanes, packet| {
            let blocked = packet::occluded16(s, tris, packet, lanes, opts, hooks.based(start));
            let mut b = lanes;
            while b != 0 {
                let k = b.trailing_zeros() as usize;
                b &= b - 1;
                emit(start + k, blocked & (1 << k) != 0);
            }
        },
        |emit, i| {
            let blocked = super::trace1::<P, H, true>(s, tris, &rays[i], &opts.cx, hooks.based(i));
            emit(i, blocked.is_some());
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What [`gather`] makes of `rays`: `(first ray, lanes)` of each packet, and the rays that
    /// go alone, in order.
    fn split(rays: &[Ray]) -> (Vec<(usize, u32)>, Vec<usize>) {
        let mut out = (Vec::new(), Vec::new());
        gather(
            rays,
            &mut out,
            |o, start, lanes, _| o.0.push((start, lanes)),
            |o, i| o.1.push(i),
        );
        out
    }

    #[test]
    fn runs_of_rays_that_point_alike_become_packets_and_the_others_go_alone() {
        let up = Ray::new([0.0; 3], [0.1, 1.0, 0.1]);
        let down = Ray::new([0.0; 3], [0.1, -1.0, 0.1]);
        // The signs of `up`, at a cosine of about 0.3 to it.
        let aside = Ray::new([0.0; 3], [1.0, 0.2, 0.1]);
        let mut invalid = up;
        invalid.dir = [f32::NAN; 3];
        let mut rays = vec![down, up, up, invalid, up, up, aside, down];
        rays.extend([up; 17]);
        let (packets, singles) = split(&rays);
        // Ray 0: its successor has other signs. Rays 1-5: four valid and an invalid one, which
        // does not end the run (a miss, alone); `aside` does. Rays 6 and 7 alone, then 16 rays
        // (a packet's most) and the last alone.
        assert_eq!(packets, [(1, 0b11011), (8, 0xFFFF)]);
        assert_eq!(singles, [0, 3, 6, 7, 24]);
        // Fewer than `MIN_PACKET_RAYS` valid rays alike: every ray alone.
        let (packets, singles) = split(&[up, up, invalid, up, down]);
        assert!(packets.is_empty());
        assert_eq!(singles, [0, 1, 2, 3, 4]);
        assert_eq!(split(&[]), (vec![], vec![]));
    }
}
