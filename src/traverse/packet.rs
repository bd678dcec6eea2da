//! 16-ray packet traversal (the paper's 4x4 packets), written once over [`Lanes`]: a packet is
//! `G = 16 / WIDTH` register groups (SSE 4, AVX2 2, AVX-512 1, scalar 16 groups of one lane).
//!
//! Every lane keeps its own `[tmin, tmax]`, clipped by the scene box; the near/far order at a
//! split comes from the direction signs, which all lanes of a traced packet share (packets with
//! mixed signs are split by octant first). Whether to visit a child is decided for the whole
//! packet from movemasks: a child is visited when any live lane needs it. The stack holds
//! (node, per-lane interval). The packet stops when every active lane has a hit no farther than
//! its current interval's end (the rest of its stack lies behind it), and occlusion stops when
//! every active lane is blocked.
//!
//! Each lane reports what the single-ray traversal reports: the kernel arithmetic per lane is the
//! same, ties go to the lower record index, and a lane only ever tests triangles the packet
//! visits, a superset of those its own traversal would test, all within its `[tnear, tfar]`.
//!
//! `unsafe` here is only the calls into the `Lanes` kernels and the `#[target_feature]` entry
//! points they are instantiated in; the traversal is generic code over the lane trait, like the
//! kernel, so it cannot live behind a safe per-ISA wrapper without being written per ISA.

use crate::accel::Structures;
use crate::kdtree::{KdTree, MAX_DEPTH_LIMIT};
use crate::kernels::dispatch::{Isa, isa_or_scalar, simd_isas};
use crate::kernels::mailbox::Mailbox;
use crate::kernels::{Blocks, Context, HitLanes, Lanes, NO_HIT, Primitive, RayLanes, valid_rays};
use crate::ray::RayPacket16;
use crate::traverse::hooks::{self, Hooks};
use crate::traverse::{single, stats};
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicU32, Ordering};

/// Per-call switches.
#[derive(Clone, Copy, Debug)]
pub struct Opts<'a> {
    /// What the kernel reads beside the records.
    pub cx: Context<'a>,
    /// Inverse mailboxing (on with `flags::MAILBOX`, unless `flags::NO_MAILBOX`).
    pub mailbox: bool,
}

/// What traversal needs of a packet beyond its rays, SoA: lanes checked for validity and clipped
/// to the scene box with the same operations as single rays, so both start from the same
/// intervals. The rays themselves are read where they are (no copy per call).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub struct Prepared {
    pub inv: [[f32; 16]; 3],
    pub tmin: [f32; 16],
    pub tmax: [f32; 16],
    /// Lanes to trace: requested, valid, and meeting the scene box.
    pub active: u32,
    /// Requested lanes traced as single rays instead, whatever their octant: rays with a
    /// subnormal coordinate (see `prepare`).
    pub subnormal: u32,
    /// Direction sign bits per axis (bit i = lane i; -0 counts as negative, like its 1/-0).
    pub signs: [u32; 3],
}

/// The closest hit of each lane: `id` is a record index, [`NO_HIT`] where none.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub struct PacketHits {
    pub t: [f32; 16],
    pub u: [f32; 16],
    pub v: [f32; 16],
    pub id: [u32; 16],
}

impl Default for PacketHits {
    fn default() -> Self {
        PacketHits {
            t: [f32::INFINITY; 16],
            u: [0.0; 16],
            v: [0.0; 16],
            id: [NO_HIT; 16],
        }
    }
}

impl Prepared {
    /// Nothing prepared yet: the start of `prepare`'s output.
    const EMPTY: Prepared = Prepared {
        inv: [[0.0; 16]; 3],
        tmin: [0.0; 16],
        tmax: [0.0; 16],
        active: 0,
        subnormal: 0,
        signs: [0; 3],
    };

    /// Lanes `lanes` (bit i = lane i) of `rays`, prepared with the scalar kernels (see
    /// `prepare`); packet calls use the ISA's own instantiation.
    pub fn new(tree: &KdTree, rays: &RayPacket16, lanes: u32) -> Prepared {
        let mut p = Prepared::EMPTY;
        // SAFETY: the scalar lanes need no particular CPU.
        unsafe { prepare::<f32, 16>(tree, rays, lanes, &mut p) };
        p
    }

    /// The active lanes of octant `o` (sign bits x, y, z in bits 0, 1, 2).
    #[inline(always)]
    fn octant_lanes(&self, o: usize) -> u32 {
        let pick = |a: usize| {
            if o >> a & 1 != 0 {
                self.signs[a]
            } else {
                !self.signs[a]
            }
        };
        self.active & pick(0) & pick(1) & pick(2)
    }
}

/// How a packet whose rays do not share direction signs is traced: one sub-packet per octant
/// holding at least this many lanes; the lanes of smaller octants go as single rays. 1 = always
/// sub-packets, 17 = always single rays. Tunable for measurement (`benches/packet.rs`).
static MIXED_MIN_LANES: AtomicU32 = AtomicU32::new(DEFAULT_MIXED_MIN_LANES);

/// The default of [`set_mixed_sign_min_lanes`], from `benches/packet.rs` (see the report there).
pub const DEFAULT_MIXED_MIN_LANES: u32 = 4;

#[doc(hidden)]
pub fn set_mixed_sign_min_lanes(n: u32) {
    MIXED_MIN_LANES.store(n, Ordering::Relaxed);
}

/// A whole packet call under one ISA ([`packet16`]): the hits of the lanes `lanes` into the
/// `PacketHits`, or (with `ANY`) the lanes blocked.
type Packet16Fn<P, H> =
    unsafe fn(&Structures, &Blocks<P>, &RayPacket16, u32, Opts<'_>, H, &mut PacketHits) -> u32;

struct PacketFns<P, H> {
    intersect: Packet16Fn<P, H>,
    occluded: Packet16Fn<P, H>,
}

/// A packet call compiled for each SIMD instruction set (one module per row of
/// [`simd_isas`]: the generic [`packet16`] with its widest lanes, as many register groups as
/// hold 16 rays), and [`fns`], the entry points of the ISA in force.
macro_rules! packet_entries {
    ($([$isa:ident, $feature:literal, $lanes:ty, $groups:literal, $lanes8:ty])*) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(non_snake_case)]
        mod x86 {
            $(pub mod $isa {
                use super::super::*;
                use std::arch::x86_64::*;

                /// # Safety
                #[doc = concat!("`", $feature, "` must be available.")]
                #[target_feature(enable = $feature)]
                pub unsafe fn packet16<P: Primitive, H: Hooks, const ANY: bool>(
                    s: &Structures,
                    tris: &Blocks<P>,
                    rays: &RayPacket16,
                    lanes: u32,
                    opts: Opts<'_>,
                    hooks: H,
                    out: &mut PacketHits,
                ) -> u32 {
                    // SAFETY: compiled with the feature, which the caller guarantees.
                    unsafe {
                        super::super::packet16::<P, $lanes, $groups, H, ANY>(
                            s, tris, rays, lanes, opts, hooks, out,
                        )
                    }
                }
            })*
        }

        /// The entry points of the ISA in force for records `P` (constant fn pointers: the
        /// match is all this costs per call).
        #[inline]
        fn fns<P: Primitive, H: Hooks>() -> PacketFns<P, H> {
            match isa_or_scalar() {
                $(#[cfg(target_arch = "x86_64")]
                Isa::$isa => PacketFns {
                    intersect: x86::$isa::packet16::<P, H, false>,
                    occluded: x86::$isa::packet16::<P, H, true>,
                },)*
                // The scalar lanes need no particular CPU: the generic entry point itself.
                _ => PacketFns {
                    intersect: packet16::<P, f32, 16, H, false>,
                    occluded: packet16::<P, f32, 16, H, true>,
                },
            }
        }
    };
}
simd_isas!(packet_entries);

/// How the active lanes of a packet are traced: as sub-packets of one octant each, and as
/// single rays.
struct Octants {
    /// Lane masks (bit i = lane i) of the sub-packets, the first `count` of them.
    packets: [u32; 8],
    count: usize,
    /// Lanes of octants too small for a sub-packet.
    singles: u32,
}

/// The [`Octants`] of the active lanes of `p`.
#[inline(always)]
fn by_octant(p: &Prepared) -> Octants {
    let mut packets = [0u32; 8];
    let a = p.active;
    // One octant: every sign mask is all-or-nothing over the active lanes.
    if a == 0 || p.signs.iter().all(|&s| s & a == 0 || s & a == a) {
        packets[0] = a;
        return Octants {
            packets,
            count: (a != 0) as usize,
            singles: 0,
        };
    }
    let min = MIXED_MIN_LANES.load(Ordering::Relaxed);
    let (mut n, mut singles) = (0, 0u32);
    for o in 0..8 {
        let lanes = p.octant_lanes(o);
        if lanes == 0 {
            continue;
        }
        if lanes.count_ones() >= min {
            packets[n] = lanes;
            n += 1;
        } else {
            stats::bump(|s| s.packet_rays_single += lanes.count_ones() as u64);
            singles |= lanes;
        }
    }
    Octants {
        packets,
        count: n,
        singles,
    }
}

/// Closest hits of the lanes `lanes` of `rays` into `out`, whose other lanes are left as they
/// are (misses, from `PacketHits::default`). `hooks` are asked before each hit is taken, lane i
/// numbered i in their block.
#[inline(always)]
pub fn intersect16<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &RayPacket16,
    lanes: u32,
    opts: Opts<'_>,
    hooks: H,
    out: &mut PacketHits,
) {
    // SAFETY: `fns` only hands out an ISA's entry points once dispatch has verified that this
    // CPU has it.
    unsafe { (fns::<P, H>().intersect)(s, tris, rays, lanes, opts, hooks, out) };
}

/// Which of the lanes `lanes` of `rays` are blocked (bit i = lane i).
#[inline(always)]
pub fn occluded16<P: Primitive, H: Hooks>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &RayPacket16,
    lanes: u32,
    opts: Opts<'_>,
    hooks: H,
) -> u32 {
    let mut out = PacketHits::default();
    // SAFETY: as in `intersect16`.
    unsafe { (fns::<P, H>().occluded)(s, tris, rays, lanes, opts, hooks, &mut out) }
}

/// A whole packet call, generic over the lanes: the rays prepared, traced by octant, and the
/// lanes of small octants traced as single rays. Compiled into each ISA's entry point, so that
/// the per-call state (`Prepared`) is built with that ISA's stores, in one call.
///
/// # Safety
/// `L`'s instruction set must be available and `G * L::WIDTH == 16`.
#[inline(always)]
unsafe fn packet16<P: Primitive, L: Lanes, const G: usize, H: Hooks, const ANY: bool>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &RayPacket16,
    lanes: u32,
    opts: Opts<'_>,
    hooks: H,
    out: &mut PacketHits,
) -> u32 {
    let Some(kd) = &s.kd else {
        return by_lane::<P, H, ANY>(s, tris, rays, lanes, opts, hooks, out);
    };
    let mut p = Prepared::EMPTY;
    // SAFETY: under the caller's ISA contract.
    unsafe { prepare::<L, G>(kd, rays, lanes, &mut p) };
    // No closures here: one not inlined would be compiled without this ISA's features.
    let Octants {
        packets,
        count,
        mut singles,
    } = by_octant(&p);
    singles |= p.subnormal;
    let mut blocked = 0u32;
    for &lanes in &packets[..count] {
        // SAFETY: under the caller's ISA contract; `lanes` is a subset of `p.active` sharing
        // one octant.
        blocked |= unsafe { trace::<P, L, G, H, ANY>(kd, tris, rays, &p, lanes, out, opts, hooks) };
    }
    blocked | by_lane::<P, H, ANY>(s, tris, rays, singles, opts, hooks, out)
}

/// The lanes `lanes` of `rays` traced one by one through the structure single rays take (the
/// lanes of small octants, and every lane of a scene without a kd-tree); returns those blocked
/// (with `ANY`) and writes the others' hits into `out`.
#[inline(always)]
fn by_lane<P: Primitive, H: Hooks, const ANY: bool>(
    s: &Structures,
    tris: &Blocks<P>,
    rays: &RayPacket16,
    mut lanes: u32,
    opts: Opts<'_>,
    hooks: H,
    out: &mut PacketHits,
) -> u32 {
    let mut blocked = 0u32;
    while lanes != 0 {
        let i = lanes.trailing_zeros() as usize;
        lanes &= lanes - 1;
        let h = super::trace1::<P, H, ANY>(s, tris, &rays.get(i), &opts.cx, hooks.based(i));
        if let Some((t, u, v, id)) = h {
            if ANY {
                blocked |= 1 << i;
            } else {
                (out.t[i], out.u[i], out.v[i], out.id[i]) = (t, u, v, id);
            }
        }
    }
    blocked
}

/// `f32::min`: the other operand where one is NaN.
#[inline(always)]
unsafe fn fmin<L: Lanes>(a: L, b: L) -> L {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { L::select(a.eq(a), L::select(b.lt(a), b, a), b) }
}

/// `f32::max`: the other operand where one is NaN.
#[inline(always)]
unsafe fn fmax<L: Lanes>(a: L, b: L) -> L {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe { L::select(a.eq(a), L::select(a.lt(b), b, a), b) }
}

/// Checks the lanes `lanes` of `rays` for validity ([`valid_rays`], the lane form of
/// [`Ray::is_valid`](crate::Ray::is_valid)) and clips them to the
/// scene box with the arithmetic of `Aabb::clip` (same operations, same NaN handling), so
/// packets start from the intervals single rays start from.
///
/// # Safety
/// `L`'s instruction set must be available and `G * L::WIDTH == 16`.
#[inline(always)]
unsafe fn prepare<L: Lanes, const G: usize>(
    tree: &KdTree,
    rays: &RayPacket16,
    lanes: u32,
    out: &mut Prepared,
) {
    let w = L::WIDTH;
    let org = [&rays.org_x, &rays.org_y, &rays.org_z];
    let dir = [&rays.dir_x, &rays.dir_y, &rays.dir_z];
    let Prepared {
        inv,
        tmin,
        tmax,
        active: out_active,
        subnormal: out_subnormal,
        signs: out_signs,
    } = out;
    let mut active = 0u32;
    let mut subnormal = 0u32;
    let mut signs = [0u32; 3];
    let b = &tree.bounds;
    // SAFETY: lane operations under the caller's ISA contract; loads and stores touch `w`
    // floats at `g * w < 16` of 16-float arrays.
    unsafe {
        let one = L::splat(1.0);
        let min_normal = L::splat(f32::MIN_POSITIVE);
        let is_subnormal = |x: L| L::mask_and(x.nonzero(), x.abs().lt(min_normal));
        for g in 0..G {
            let at = g * w;
            let ld = |a: &[f32; 16]| L::load(a.as_ptr().add(at));
            let o = [ld(org[0]), ld(org[1]), ld(org[2])];
            let d = [ld(dir[0]), ld(dir[1]), ld(dir[2])];
            let tnear = L::load(rays.tnear.as_ptr().add(at));
            let tfar = L::load(rays.tfar.as_ptr().add(at));
            let mut ok = valid_rays(&o, &d, tnear, tfar);
            // Distances end at single::T_LIMIT, as in single.rs (invalid lanes, NaN included, are
            // dropped by `ok`).
            let limit = L::splat(single::T_LIMIT);
            let (mut lo, mut hi) = (tnear, L::select(limit.lt(tfar), limit, tfar));
            let mut sub = L::mask_from_bits(0);
            for a in 0..3 {
                sub = L::mask_or(sub, L::mask_or(is_subnormal(o[a]), is_subnormal(d[a])));
                let ia = one.div(d[a]);
                ia.store(inv[a].as_mut_ptr().add(at));
                let t0 = L::splat(b.min[a]).sub(o[a]).mul(ia);
                let t1 = L::splat(b.max[a]).sub(o[a]).mul(ia);
                // A NaN (origin on a face, zero component) leaves the slab unbounded, as in
                // Aabb::clip.
                let slab = L::mask_and(t0.eq(t0), t1.eq(t1));
                lo = L::select(slab, fmax(lo, fmin(t0, t1)), lo);
                hi = L::select(slab, fmin(hi, fmax(t0, t1)), hi);
                signs[a] |= L::sign_bits(d[a]) << at;
            }
            // Conservative by a few ulps, as single.rs: no cell holding a hit is skipped, and
            // the interval is widened before it is found empty.
            let (lo, hi) = (widen(lo, -single::SLACK), widen(hi, single::SLACK));
            ok = L::mask_and(ok, lo.le(hi));
            lo.store(tmin.as_mut_ptr().add(at));
            hi.store(tmax.as_mut_ptr().add(at));
            active |= L::mask_bits(ok) << at;
            subnormal |= L::mask_bits(sub) << at;
        }
    }
    // A subnormal direction component has an infinite reciprocal, so the kd walk sees the ray
    // cross no plane while the hit test finds it moving; a subnormal origin beside a triangle of
    // subnormal coordinates puts a hit of the test by rounding outside the triangle's cells.
    // The wide BVH's widened boxes find those hits; such a lane takes that walk in every path.
    *out_subnormal = subnormal & lanes;
    *out_active = active & lanes & !subnormal;
    *out_signs = signs;
}

/// A stack entry: the far child and each lane's interval in it.
#[derive(Clone, Copy)]
struct Entry<L, const G: usize> {
    node: u32,
    tmin: [L; G],
    tmax: [L; G],
}

/// The generic packet traversal (see the module comment).
///
/// # Safety
/// `L`'s instruction set must be available and `G * L::WIDTH == 16`; `active` is a subset of
/// `p.active` whose lanes share one octant.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn trace<P: Primitive, L: Lanes, const G: usize, H: Hooks, const ANY: bool>(
    tree: &KdTree,
    tris: &Blocks<P>,
    packet: &RayPacket16,
    p: &Prepared,
    mut active: u32,
    out: &mut PacketHits,
    opts: Opts<'_>,
    hooks: H,
) -> u32 {
    debug_assert_eq!(G * L::WIDTH, 16);
    debug_assert_eq!(active & !p.active, 0);
    let w = L::WIDTH;
    let all = 0xFFFFu32;
    let first = active.trailing_zeros() as usize;
    // Shared signs: the child below the plane comes first where the direction is positive (the
    // sign of 1/dir, as in single.rs, so -0 counts as negative like its -inf).
    let neg = p.signs.map(|s| s >> first & 1 != 0);
    // SAFETY: lane operations under the caller's ISA contract; loads read `w` floats at
    // `g * w < 16` from 16-float arrays (the volatile ones from `PacketHits`, 64-byte aligned,
    // so at a multiple of `L`'s size and alignment).
    unsafe {
        // Register groups loaded with functions, not closures or `array::from_fn`: those are
        // compiled on their own when not inlined, without this function's instruction set.
        let r = packet;
        let org: [[L; G]; 3] = [groups(&r.org_x), groups(&r.org_y), groups(&r.org_z)];
        let inv: [[L; G]; 3] = [groups(&p.inv[0]), groups(&p.inv[1]), groups(&p.inv[2])];
        let dir: [[L; G]; 3] = [groups(&r.dir_x), groups(&r.dir_y), groups(&r.dir_z)];
        let (tnear, tfar): ([L; G], [L; G]) = (groups(&r.tnear), groups(&r.tfar));
        let ray = |g: usize| RayLanes {
            org: [org[0][g], org[1][g], org[2][g]],
            dir: [dir[0][g], dir[1][g], dir[2][g]],
            tnear: tnear[g],
        };
        let mut rays = [ray(0); G];
        let zero = L::splat(0.0);
        let mut hit = [HitLanes {
            t: zero,
            u: zero,
            v: zero,
            id: L::ids_splat(NO_HIT),
            pending: L::mask_from_bits(0),
        }; G];
        for g in 0..G {
            rays[g] = ray(g);
            hit[g].t = tfar[g];
        }
        let mut tmin: [L; G] = groups(&p.tmin);
        let mut tmax: [L; G] = groups(&p.tmax);
        let mut act = masks::<L, G>(active);
        let mut pre = [P::prepare(&rays[0], act[0], &opts.cx); G];
        // Active lanes whose current interval is not empty, kept up to date where the interval
        // changes (push, pop, a lane leaving the packet) instead of per node: descending into
        // one child keeps every interval.
        let mut live = act;
        let mut tmin_lo = tmin;
        let mut tmax_hi = tmax;
        for g in 0..G {
            pre[g] = P::prepare(&rays[g], act[g], &opts.cx);
            live[g] = L::mask_and(tmin[g].le(tmax[g]), act[g]);
            tmin_lo[g] = widen(tmin[g], -single::SLACK);
            tmax_hi[g] = widen(tmax[g], single::SLACK);
        }
        let traced = active;
        let mut blocked = 0u32;
        let mut unordered = 0u32;
        let mut mailbox = Mailbox::<L>::new();
        let mut stack: [MaybeUninit<Entry<L, G>>; MAX_DEPTH_LIMIT as usize + 1] =
            [const { MaybeUninit::uninit() }; MAX_DEPTH_LIMIT as usize + 1];
        let mut sp = 0usize;
        let mut node = 0usize;
        stats::bump(|s| s.packets += 1);

        'traverse: loop {
            stats::bump(|s| s.packet_nodes += 1);
            let n = &tree.nodes[node];
            if !n.is_leaf() {
                let a = n.axis();
                let split = L::splat(n.split());
                let mut tsplit = [split; G];
                let mut near_bits = 0u32;
                let mut far_bits = 0u32;
                for g in 0..G {
                    // Same expression as single.rs: bit-identical split distances.
                    let t = split.sub(org[a][g]).mul(inv[a][g]);
                    tsplit[g] = t;
                    // The rounded crossing widened by a few ulps each way, as in single.rs.
                    // The crossing is compared with the interval widened by a few ulps each
                    // way (kept up to date where the interval changes), as in single.rs: the
                    // widening stays off this chain of dependent operations, which a packet
                    // runs once per node. NaN (origin on the plane, parallel ray) needs both
                    // children, as in single.rs: both compares are false on NaN.
                    near_bits |= L::mask_bits(L::mask_andnot(live[g], t.lt(tmin_lo[g]))) << (g * w);
                    far_bits |= L::mask_bits(L::mask_andnot(live[g], tmax_hi[g].lt(t))) << (g * w);
                }
                let (near, far) = if neg[a] {
                    (n.first_child() + 1, n.first_child())
                } else {
                    (n.first_child(), n.first_child() + 1)
                };
                if far_bits == 0 {
                    if near_bits != 0 {
                        node = near;
                        continue;
                    }
                    // No live lane here: fall through to the stack.
                } else if near_bits == 0 {
                    node = far;
                    continue;
                } else {
                    let mut e = Entry {
                        node: far as u32,
                        tmin,
                        tmax,
                    };
                    for g in 0..G {
                        let t = tsplit[g];
                        // A NaN lane sees both children over the same interval: its stack is
                        // no longer front to back, so it may not stop at its first hit (below).
                        // Only here: such a lane needs both children.
                        unordered |= L::mask_bits(L::mask_andnot(live[g], t.eq(t))) << (g * w);
                        // max(t_lo, tmin) and min(t_hi, tmax), keeping the interval on NaN.
                        let (t_lo, t_hi) = (widen(t, -single::SLACK), widen(t, single::SLACK));
                        e.tmin[g] = L::select(tmin[g].lt(t_lo), t_lo, tmin[g]);
                        tmax[g] = L::select(t_hi.lt(tmax[g]), t_hi, tmax[g]);
                        tmax_hi[g] = widen(tmax[g], single::SLACK);
                        live[g] = L::mask_and(live[g], tmin[g].le(tmax[g]));
                    }
                    // A child that is an empty leaf holds nothing to test: not pushed, not
                    // visited (a skipped near child is left as a pop of `e` would leave it).
                    // Shadow packets, which start among the surfaces, gain most from it.
                    let empty = |i: usize| {
                        let c = &tree.nodes[i];
                        c.is_leaf() && c.count() == 0
                    };
                    if empty(far) {
                        node = near;
                        continue;
                    }
                    if !empty(near) {
                        stack[sp].write(e);
                        sp += 1;
                        node = near;
                        continue;
                    }
                    let iv = (&mut tmin, &mut tmax, &mut tmin_lo, &mut tmax_hi);
                    if resume(&e, &hit, &act, iv, &mut live) != 0 {
                        node = far;
                        continue;
                    }
                    // No live lane in the far child either: on to the stack.
                }
            } else {
                // Only the lanes whose interval reaches this leaf are tested, as a single ray
                // is tested only in the leaves it visits: a triangle outside a lane's cells can
                // still pass the kernel by rounding (a ray starting on a surface), and testing
                // it would make packets and single rays disagree.
                let mut leaf = 0u32;
                for (g, l) in live.iter().enumerate() {
                    leaf |= L::mask_bits(*l) << (g * w);
                }
                for &prim in n.prims(&tree.refs) {
                    // No lane left to test here (every live one blocked, with `ANY`).
                    if leaf == 0 {
                        break;
                    }
                    let test = if opts.mailbox {
                        mailbox.untested(prim, leaf)
                    } else {
                        leaf
                    };
                    if test == 0 {
                        stats::bump(|s| s.mailbox_skips += 1);
                        continue;
                    }
                    stats::bump(|s| s.packet_tests += 1);
                    let tm = masks::<L, G>(test);
                    let tri = &tris.get(prim as usize);
                    let mut hits = 0u32;
                    for g in 0..G {
                        let m = hooks::test::<P, L, H, ANY, false>(
                            tri,
                            prim,
                            &rays[g],
                            &pre[g],
                            &mut hit[g],
                            tm[g],
                            &opts.cx,
                            &hooks,
                            (g * w) as u32,
                        );
                        if ANY {
                            hits |= L::mask_bits(m) << (g * w);
                        }
                    }
                    if ANY && hits != 0 {
                        blocked |= hits;
                        active &= !hits;
                        leaf &= !hits;
                        if active == 0 {
                            break 'traverse;
                        }
                        act = masks::<L, G>(active);
                        for g in 0..G {
                            live[g] = L::mask_and(live[g], act[g]);
                        }
                    }
                }
                // Lanes a test left pending (near an edge): the leaf again for them, deciding
                // every edge (tests repeated on a lane give the same hit, so the closest and
                // its tie-break are those of a single pass).
                let mut pending = 0u32;
                for (g, h) in hit.iter_mut().enumerate() {
                    pending |= L::mask_bits(h.pending) << (g * w);
                    h.pending = L::mask_from_bits(0);
                }
                pending &= leaf;
                if pending != 0 {
                    let pm = masks::<L, G>(pending);
                    let mut hits = 0u32;
                    for &prim in n.prims(&tree.refs) {
                        let tri = &tris.get(prim as usize);
                        for g in 0..G {
                            let m = hooks::test::<P, L, H, ANY, true>(
                                tri,
                                prim,
                                &rays[g],
                                &pre[g],
                                &mut hit[g],
                                pm[g],
                                &opts.cx,
                                &hooks,
                                (g * w) as u32,
                            );
                            if ANY {
                                hits |= L::mask_bits(m) << (g * w);
                            }
                        }
                    }
                    if ANY && hits != 0 {
                        blocked |= hits;
                        active &= !hits;
                        if active == 0 {
                            break 'traverse;
                        }
                        act = masks::<L, G>(active);
                        for g in 0..G {
                            live[g] = L::mask_and(live[g], act[g]);
                        }
                    }
                }
                // Lanes whose hit (or tfar) lies within the current interval are done: the rest
                // of their stack starts at or beyond it.
                let mut done = !active & all;
                for g in 0..G {
                    // The next cell may start up to 2 slacks before tmax (its bound was widened
                    // down, this one up): only a hit before that ends the lane.
                    let start = widen(tmax[g], -3.0 * single::SLACK);
                    done |= L::mask_bits(hit[g].t.lt(start)) << (g * w);
                }
                done &= !(unordered & active);
                if done & all == all {
                    break;
                }
            }
            loop {
                if sp == 0 {
                    break 'traverse;
                }
                sp -= 1;
                let e = stack[sp].assume_init_read();
                let iv = (&mut tmin, &mut tmax, &mut tmin_lo, &mut tmax_hi);
                if resume(&e, &hit, &act, iv, &mut live) != 0 {
                    node = e.node as usize;
                    break;
                }
            }
        }

        if !ANY {
            // Blend into `out` under the traced lanes: other octants' lanes are theirs. The
            // old values are read volatile: see `kernels::primitive::accept` for why (a masked store).
            let keep = masks::<L, G>(traced);
            for (g, h) in hit.iter().enumerate() {
                let at = g * w;
                let t = out.t.as_mut_ptr().add(at);
                L::select(keep[g], h.t, std::ptr::read_volatile(t as *const L)).store(t);
                let u = out.u.as_mut_ptr().add(at);
                L::select(keep[g], h.u, std::ptr::read_volatile(u as *const L)).store(u);
                let v = out.v.as_mut_ptr().add(at);
                L::select(keep[g], h.v, std::ptr::read_volatile(v as *const L)).store(v);
                let id = out.id.as_mut_ptr().add(at);
                L::ids_store(L::ids_select(keep[g], h.id, L::ids_load(id)), id);
            }
        }
        blocked
    }
}

/// The interval bounds a traversal keeps per lane: `tmin`, `tmax`, and both widened for the
/// split decisions.
type Bounds<'a, L, const G: usize> = (
    &'a mut [L; G],
    &'a mut [L; G],
    &'a mut [L; G],
    &'a mut [L; G],
);

/// Takes up the cell of entry `e` (popped, or a far child entered directly): its interval,
/// clipped to each lane's closest hit so far (nothing beyond it matters). Returns the lanes of
/// `act` live in it.
///
/// # Safety
/// `L`'s instruction set must be available.
#[inline(always)]
unsafe fn resume<L: Lanes, const G: usize>(
    e: &Entry<L, G>,
    hit: &[HitLanes<L>; G],
    act: &[L::Mask; G],
    (tmin, tmax, tmin_lo, tmax_hi): Bounds<'_, L, G>,
    live: &mut [L::Mask; G],
) -> u32 {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let mut live_bits = 0u32;
        for g in 0..G {
            tmin[g] = e.tmin[g];
            tmax[g] = L::select(hit[g].t.lt(e.tmax[g]), hit[g].t, e.tmax[g]);
            tmin_lo[g] = widen(tmin[g], -single::SLACK);
            tmax_hi[g] = widen(tmax[g], single::SLACK);
            live[g] = L::mask_and(tmin[g].le(tmax[g]), act[g]);
            live_bits |= L::mask_bits(live[g]);
        }
        live_bits
    }
}

/// The 16 floats of `a` as `G` register groups.
///
/// # Safety
/// `L`'s instruction set must be available and `G * L::WIDTH == 16`.
#[inline(always)]
unsafe fn groups<L: Lanes, const G: usize>(a: &[f32; 16]) -> [L; G] {
    // SAFETY: `G` loads of `WIDTH` floats inside the 16, under the caller's ISA contract.
    unsafe {
        let mut out = [L::splat(0.0); G];
        for (g, o) in out.iter_mut().enumerate() {
            *o = L::load(a.as_ptr().add(g * L::WIDTH));
        }
        out
    }
}

/// Lane bits (bit i = lane i) as `G` register-group masks.
///
/// # Safety
/// `L`'s instruction set must be available and `G * L::WIDTH == 16`.
#[inline(always)]
unsafe fn masks<L: Lanes, const G: usize>(bits: u32) -> [L::Mask; G] {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let mut out = [L::mask_from_bits(0); G];
        for (g, o) in out.iter_mut().enumerate() {
            *o = L::mask_from_bits(bits >> (g * L::WIDTH));
        }
        out
    }
}

/// `t + f * |t|` per lane: moves an interval bound outward by the relative slack `f` (negative
/// `f` toward -inf).
#[inline(always)]
unsafe fn widen<L: Lanes>(t: L, f: f32) -> L {
    // SAFETY: lane operations under the caller's ISA contract.
    unsafe {
        let neg = t.lt(L::splat(0.0));
        L::select(neg, t.mul(L::splat(1.0 - f)), t.mul(L::splat(1.0 + f)))
    }
}
