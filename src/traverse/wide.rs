//! Single-ray traversal of the wide BVH ([`crate::wide`]): at each node the ray is tested
//! against all eight child boxes at once, the children it enters are visited nearest first (the
//! others stacked with their entry distance), and the walk ends when no stacked box starts
//! before the closest hit. A leaf is a run of consecutive records that starts a block of the
//! records' storage ([`Blocks`]), tested four at once where the intersector has that form (a
//! record per lane, each field one load, [`Primitive::intersect_lanes`]) and one at a time
//! otherwise, with the arithmetic every path shares, so single rays, packets and streams report
//! the same hits.
//!
//! Written once over [`Lanes`]: the eight boxes are `8 / WIDTH` vectors (AVX2 one, SSE two,
//! scalar eight); each ISA's entry point is this code compiled with its features.

use super::KernelHit;
use crate::kernels::dispatch::{Isa, isa_or_scalar, simd_isas};
use crate::kernels::{Blocks, Context, Lanes, Primitive};
use crate::ray::Ray;
use crate::traverse::{SingleRay, hooks::Hooks, stats};
use crate::wide::{Child, MAX_DEPTH, WIDTH, WideBvh, WideNode};
use std::mem::MaybeUninit;
use std::ops::Range;

/// A single ray's closest hit, or `None`. With `ANY`, stops at the first hit found (occlusion);
/// `t`, `u`, `v` are then that hit's. An invalid ray ([`Ray::is_valid`]) misses. `hooks` are
/// asked before each hit is taken.
#[inline]
pub fn trace<P: Primitive, H: Hooks, const ANY: bool>(
    w: &WideBvh,
    tris: &Blocks<P>,
    ray: &Ray,
    cx: &Context<'_>,
    hooks: H,
) -> Option<KernelHit> {
    // SAFETY: `walk_fn` hands out an ISA's entry point only once dispatch has verified that this
    // CPU has it.
    unsafe { walk_fn::<P, H, ANY>()(w, tris, ray, cx, hooks) }
}

type WalkFn<P, H> = unsafe fn(&WideBvh, &Blocks<P>, &Ray, &Context<'_>, H) -> Option<KernelHit>;

/// The walk compiled for each SIMD instruction set (one module per row of
/// [`simd_isas`]), and [`walk_fn`], the entry point of the ISA in force.
macro_rules! walk_entries {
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
                pub unsafe fn walk<P: Primitive, H: Hooks, const ANY: bool>(
                    w: &WideBvh,
                    tris: &Blocks<P>,
                    ray: &Ray,
                    cx: &Context<'_>,
                    hooks: H,
                ) -> Option<KernelHit> {
                    // SAFETY: compiled with the feature, which the caller guarantees.
                    unsafe {
                        super::super::walk::<P, $lanes8, H, ANY>(w, tris, ray, cx, hooks, leaf::<P, H, ANY>)
                    }
                }

                /// # Safety
                #[doc = concat!("`", $feature, "` must be available.")]
                #[target_feature(enable = $feature)]
                #[inline(never)]
                unsafe fn leaf<P: Primitive, H: Hooks, const ANY: bool>(
                    r: &mut SingleRay<P, H>,
                    records: Range<usize>,
                    tris: &Blocks<P>,
                    cx: &Context<'_>,
                ) -> bool {
                    // SAFETY: compiled with the feature, which the caller guarantees; each
                    // of these ISAs has SSE4.1's four lanes, the width of a leaf's blocks.
                    unsafe { r.test_run::<__m128, ANY>(records, tris, cx, exact::<P, H, ANY>) }
                }

                /// The exact pass of a leaf ([`SingleRay::exact_run`]), out of line: rare.
                ///
                /// # Safety
                #[doc = concat!("`", $feature, "` must be available.")]
                #[target_feature(enable = $feature)]
                #[inline(never)]
                #[cold]
                unsafe fn exact<P: Primitive, H: Hooks, const ANY: bool>(
                    r: &mut SingleRay<P, H>,
                    records: Range<usize>,
                    tris: &Blocks<P>,
                    cx: &Context<'_>,
                ) -> bool {
                    // SAFETY: as `leaf`.
                    unsafe { r.exact_run::<__m128, ANY>(records, tris, cx) }
                }
            })*
        }

        /// The entry point of the ISA in force (a constant fn pointer per ISA: the match is
        /// all the dispatch costs per ray).
        #[inline(always)]
        fn walk_fn<P: Primitive, H: Hooks, const ANY: bool>() -> WalkFn<P, H> {
            match isa_or_scalar() {
                $(#[cfg(target_arch = "x86_64")]
                Isa::$isa => x86::$isa::walk::<P, H, ANY>,)*
                _ => |w, tris, ray, cx, hooks| {
                    // SAFETY: the scalar lanes need no particular CPU.
                    unsafe { walk::<P, f32, H, ANY>(w, tris, ray, cx, hooks, scalar_leaf::<P, H, ANY>) }
                },
            }
        }
    };
}
simd_isas!(walk_entries);

/// What the box tests need of the ray, per axis: its origin and the reciprocals its near and
/// far planes' distances are taken with, where in a node's planes (`planes`, row after row) its
/// near and far planes are (the minima are near for a positive direction), and which direction
/// components are zero.
struct BoxRay {
    org: [f32; 3],
    /// The negated reciprocal direction (see [`enter`]), for the near planes and the far ones:
    /// for a [`BoxRay::plain`] ray rounded by the slack toward a nearer entry and a farther exit
    /// ([`SLACK`]), else the same value twice.
    near_ninv: [f32; 3],
    far_ninv: [f32; 3],
    /// The start of the ray's interval, widened by the slack for a plain ray.
    tnear: f32,
    /// The offsets in `planes` (in floats) of the near planes' rows (x, y, z), then the far
    /// planes'.
    rows: &'static [usize; 6],
    /// A bit per zero direction component (x in bit 0): the walk then tests its boxes with
    /// the zero components' form.
    flat: u32,
    /// No zero direction component and `tnear >= 0`, as nearly every ray: its boxes are tested
    /// in the short form ([`enter`]).
    plain: bool,
}

/// [`BoxRay::rows`] for each set of negative direction components (x in bit 0).
static ROWS: [[usize; 6]; 8] = {
    let mut rows = [[0; 6]; 8];
    let mut neg = 0;
    while neg < 8 {
        let mut a = 0;
        while a < 3 {
            let n = neg >> a & 1;
            rows[neg][a] = (a + 3 * n) * WIDTH;
            rows[neg][3 + a] = (a + 3 - 3 * n) * WIDTH;
            a += 1;
        }
        neg += 1;
    }
    rows
};

impl BoxRay {
    #[inline(always)]
    fn new(ray: &Ray) -> BoxRay {
        // A zero component's slab is decided by where the origin lies, not by distances: an
        // infinite reciprocal makes them `0 * inf` on a plane through the origin, and a tiny
        // stand-in component moves the ray by an amount that grows with the distance, off the
        // boxes of a ray whose long `t` range reaches them (a short direction from far away).
        let d = ray.dir;
        let bits =
            |f: fn(f32) -> bool| f(d[0]) as u32 | (f(d[1]) as u32) << 1 | (f(d[2]) as u32) << 2;
        let flat = bits(|c| c == 0.0);
        // The sign bit decides, as it does for the packets; a zero component's slab reads
        // the minima as its lower planes whatever its sign (see `enter`). Bits, not branches:
        // the signs of a path tracer's rays are not predictable.
        let neg = bits(|c| c.to_bits() >> 31 != 0) & !flat;
        // A zero component's reciprocal (infinite) is never read.
        let ninv = d.map(|c| -1.0 / c);
        let plain = flat == 0 && ray.tnear >= 0.0;
        let down = if plain { 1.0 - SLACK } else { 1.0 };
        let up = if plain { 1.0 + SLACK } else { 1.0 };
        BoxRay {
            org: ray.org,
            near_ninv: ninv.map(|c| c * down),
            far_ninv: ninv.map(|c| c * up),
            // Toward zero for a plain ray, whose `tnear` is not negative.
            tnear: ray.tnear * down,
            rows: &ROWS[neg as usize],
            flat,
            plain,
        }
    }
}

/// A ray's box-test operands in lanes, for its closest hit so far. Set up again after each
/// leaf: the leaf's call keeps no vector registers, and between two leaves the walk makes no
/// call, so there they stay in registers.
struct BoxLanes<L> {
    org: [L; 3],
    near_ninv: [L; 3],
    far_ninv: [L; 3],
    tnear: L,
    /// The closest hit, widened by the slack for a plain ray.
    tfar: L,
    /// The farthest entry distance at which a box is entered: the closest hit widened by the
    /// slack (what the exit is compared with, as a plain ray's `tfar`).
    reach: f32,
    /// [`BoxRay::rows`].
    rows: &'static [usize; 6],
}

impl<L: Lanes> BoxLanes<L> {
    /// `PLAIN`: [`BoxRay::plain`].
    ///
    /// # Safety
    /// `L`'s instruction set must be available.
    #[inline(always)]
    unsafe fn new<const PLAIN: bool>(r: &BoxRay, t: f32) -> BoxLanes<L> {
        let widened = t * (1.0 + SLACK);
        // Not `f32::max`: `t` is never NaN, and this is one instruction.
        let reach = if widened > t { widened } else { t };
        // SAFETY: under the caller's ISA contract.
        unsafe {
            BoxLanes {
                org: r.org.map(|c| L::splat(c)),
                near_ninv: r.near_ninv.map(|c| L::splat(c)),
                far_ninv: r.far_ninv.map(|c| L::splat(c)),
                tnear: L::splat(r.tnear),
                tfar: L::splat(if PLAIN { reach } else { t }),
                reach,
                rows: r.rows,
            }
        }
    }
}

/// Deepest stack: every wide level consumes at least one level of the binary tree it was
/// collapsed from, and pushes at most seven entries; and the root, stacked first.
const STACK: usize = (WIDTH - 1) * MAX_DEPTH + 2;

/// A leaf's test, out of line: the walk's loop over nodes keeps its registers.
type LeafFn<P, H> = unsafe fn(&mut SingleRay<P, H>, Range<usize>, &Blocks<P>, &Context<'_>) -> bool;

/// A leaf's test in scalar lanes ([`SingleRay::test_run`]; the SIMD entry points have their
/// own, in four lanes). Its records are not prefetched again here: the block's loads are
/// independent and issue at once.
#[inline(never)]
fn scalar_leaf<P: Primitive, H: Hooks, const ANY: bool>(
    r: &mut SingleRay<P, H>,
    records: Range<usize>,
    tris: &Blocks<P>,
    cx: &Context<'_>,
) -> bool {
    // SAFETY: the scalar lanes need no particular CPU (and their exact pass is the one
    // record at a time of `SingleRay::test`, which `test_run` takes for them).
    unsafe { r.test_run::<f32, ANY>(records, tris, cx, SingleRay::exact_run::<f32, ANY>) }
}

/// The walk (see the module comment): the boxes tested in lanes `L`, each leaf by `leaf`.
///
/// # Safety
/// `L`'s instruction set and `leaf`'s must be available, and `L::WIDTH` must divide [`WIDTH`].
#[inline(always)]
unsafe fn walk<P: Primitive, L: Lanes, H: Hooks, const ANY: bool>(
    w: &WideBvh,
    tris: &Blocks<P>,
    ray: &Ray,
    cx: &Context<'_>,
    hooks: H,
    leaf: LeafFn<P, H>,
) -> Option<KernelHit> {
    // Read once, a field at a time (`Ray::load`): the caller has likely just written it.
    let ray = &ray.load();
    if !ray.is_valid() || w.root.is_empty() {
        return None;
    }
    let br = BoxRay::new(ray);
    // The plain form is the one nearly every ray takes: its three slabs unrolled, without a
    // test per axis or a widening per node, and the choice of form made once, not per node.
    // SAFETY: under the caller's ISA contract.
    unsafe {
        if br.plain {
            walk_from::<P, L, H, ANY, true>(w, tris, ray, &br, cx, hooks, leaf)
        } else {
            walk_from::<P, L, H, ANY, false>(w, tris, ray, &br, cx, hooks, leaf)
        }
    }
}

/// The walk of a valid ray from the root, its boxes tested in the form `PLAIN` ([`enter`]).
///
/// # Safety
/// As [`walk`].
#[inline(always)]
unsafe fn walk_from<P: Primitive, L: Lanes, H: Hooks, const ANY: bool, const PLAIN: bool>(
    w: &WideBvh,
    tris: &Blocks<P>,
    ray: &Ray,
    br: &BoxRay,
    cx: &Context<'_>,
    hooks: H,
    leaf: LeafFn<P, H>,
) -> Option<KernelHit> {
    let mut r = SingleRay::<P, H>::new(ray, hooks);
    // Not zeroed: most rays use a few entries of it. The root is its first entry: every
    // descent, the first too, starts with a pop.
    let mut stack = [MaybeUninit::<(Child, f32)>::uninit(); STACK];
    stack[0].write((w.root, f32::NEG_INFINITY));
    let mut sp = 1usize;
    stats::bump(|s| s.single_rays += 1);
    loop {
        // SAFETY: under the caller's ISA contract.
        let k = unsafe { BoxLanes::<L>::new::<PLAIN>(br, r.hit.t) };
        let Some(mut node) = pop(&stack, &mut sp, k.reach) else {
            return r.result();
        };
        while node.is_node() {
            stats::bump(|s| s.single_nodes += 1);
            let n = &w.nodes[node.word as usize];
            // SAFETY: under the caller's ISA contract.
            let entered = unsafe { enter::<L, PLAIN>(n, br, &k) };
            node = match order::<P, ANY>(w, tris, n, &entered, &mut stack, &mut sp) {
                Some(next) => next,
                None => match pop(&stack, &mut sp, k.reach) {
                    Some(c) => c,
                    None => return r.result(),
                },
            };
        }
        stats::bump(|s| {
            s.single_nodes += 1;
            s.single_leaves += 1;
        });
        // SAFETY: under the caller's ISA contract.
        if unsafe { leaf(&mut r, node.records(), tris, cx) } {
            return r.result();
        }
    }
}

/// The nearest stacked box that starts no later than `reach`, the closest hit widened by the
/// slack that the box test allows the far end (inclusive: a tie of lower index may lie there),
/// so that a box is entered, whether visited at once or stacked, on the same terms; `None` when
/// none is left.
#[inline(always)]
fn pop(stack: &[MaybeUninit<(Child, f32)>; STACK], sp: &mut usize, reach: f32) -> Option<Child> {
    while *sp > 0 {
        *sp -= 1;
        // SAFETY: every entry below `sp` was written by a push.
        let (c, d) = unsafe { stack[*sp].assume_init() };
        if d <= reach {
            return Some(c);
        }
    }
    None
}

/// The children of a node a ray enters within `[tnear, tfar]`: a bit per slot, and each slot's
/// entry distance.
struct Entered {
    bits: u32,
    tmin: [f32; WIDTH],
}

/// The slab test of the ray against the node's eight boxes, within `[tnear, tfar]`. A plane at
/// `p` is at distance `(p - org) * inv`: a subtraction and a multiply per plane and lane, each
/// rounded once, so the distance is within 2 ulps of the exact one (the subtraction is exact
/// where `p` and `org` are close), and the interval, widened by 4 ulps (as the kd walk's is),
/// holds the exact one. A fused `p * inv - org * inv` would save an operation and lose that
/// bound where the origin is far from the world's and near the plane. It is computed as
/// `(org - p) * -inv`, the same value (negation is exact; a zero distance may come out `-0`),
/// so that the plane is read by the subtraction itself, not loaded first. A slab whose distance is
/// NaN (a subnormal direction component, whose reciprocal is infinite, on a plane through the
/// origin) bounds nothing: `max` and `min` keep their second operand where the first is NaN.
///
/// `PLAIN` ([`BoxRay::plain`]): the widening is in the reciprocals and the interval's ends, set
/// up once per ray, not per node. It moves a positive distance the right way and a negative one
/// the wrong way, which is harmless there: a near plane's negative distance is below `tnear >= 0`
/// anyway, and a far plane's is negative only where the exact one is (the subtraction's sign is
/// exact), so the box lies behind the origin and is missed with or without the widening. Else
/// (zero components, or a negative `tnear`) the interval is widened after the slabs, per node.
///
/// An unused slot's empty box is never entered: its planes are infinite, so each distance is an
/// infinity (never NaN: the reciprocals are never zero in the ray domain), the entry `+inf`.
///
/// # Safety
/// `L`'s instruction set must be available, and `L::WIDTH` must divide [`WIDTH`].
#[inline(always)]
unsafe fn enter<L: Lanes, const PLAIN: bool>(n: &WideNode, r: &BoxRay, k: &BoxLanes<L>) -> Entered {
    let mut e = Entered {
        bits: 0,
        tmin: [0.0; WIDTH],
    };
    // The six rows of planes, one after another.
    let p = n.planes.as_ptr() as *const f32;
    // SAFETY: lane operations under the caller's ISA contract; every load and store is of
    // `L::WIDTH` values at `at + L::WIDTH <= WIDTH` of a `WIDTH`-value row (`rows` holds row
    // starts in `planes`, in floats).
    unsafe {
        for at in (0..WIDTH).step_by(L::WIDTH) {
            let mut lo = k.tnear;
            let mut hi = k.tfar;
            for a in 0..3 {
                let pn = L::load(p.add(k.rows[a] + at));
                let pf = L::load(p.add(k.rows[3 + a] + at));
                if !PLAIN && r.flat >> a & 1 != 0 {
                    // The origin between the planes, or no entry; `pn` holds the minima here.
                    let inside = L::mask_and(pn.le(k.org[a]), k.org[a].le(pf));
                    lo = L::select(inside, lo, L::splat(f32::INFINITY));
                    continue;
                }
                lo = k.org[a].sub(pn).mul(k.near_ninv[a]).max(lo);
                hi = k.org[a].sub(pf).mul(k.far_ninv[a]).min(hi);
            }
            if !PLAIN {
                // Toward -inf and +inf for the usual signs (an end of the other sign is left
                // as is).
                lo = lo.mul(L::splat(1.0 - SLACK)).min(lo);
                hi = hi.mul(L::splat(1.0 + SLACK)).max(hi);
            }
            e.bits |= L::mask_bits(lo.le(hi)) << at;
            lo.store(e.tmin.as_mut_ptr().add(at));
        }
    }
    e
}

/// Relative slack of the box distances: 4 ulps, more than the rounding of a plane's distance.
const SLACK: f32 = 4.0 * f32::EPSILON;

/// Where the walk goes from a node: the nearest entered child, with the other entered children
/// pushed farthest first; for occlusion, the highest entered slot, the others pushed unsorted.
/// `None` when it enters none.
///
/// The order is decided without data-dependent branches where it is cheap to: two children by
/// a select, three and four by a sorting network over keys that order as the entry distances do
/// and carry the slot ([`order_key`]), more (rare) by sorting the same keys. A mispredicted
/// branch costs as much as the box test of a node.
#[inline(always)]
fn order<P: Primitive, const ANY: bool>(
    w: &WideBvh,
    tris: &Blocks<P>,
    n: &WideNode,
    e: &Entered,
    stack: &mut [MaybeUninit<(Child, f32)>; STACK],
    sp: &mut usize,
) -> Option<Child> {
    let bits = e.bits;
    let count = bits.count_ones() as usize;
    if count == 0 {
        return None;
    }
    if count == 1 {
        return Some(n.child(bits.trailing_zeros() as usize));
    }
    if ANY {
        // Any hit ends the walk, so no order by distance: the highest entered slot visited
        // first, the others stacked from the lowest (measured: faster for occlusion than the
        // nearest first, and than the lowest slot first).
        let last = 31 - bits.leading_zeros() as usize;
        let mut rest = bits & !(1 << last);
        while rest != 0 {
            let slot = rest.trailing_zeros() as usize;
            rest &= rest - 1;
            push(w, tris, n.child(slot), e.tmin[slot], stack, sp);
        }
        return Some(n.child(last));
    }
    if count == 2 {
        // The commonest case after one: the two distances compared as floats (no keys; a
        // tie visits the lower slot first) and a select, no loop.
        let a = bits.trailing_zeros() as usize;
        let b = (bits & (bits - 1)).trailing_zeros() as usize;
        let (near, far) = if e.tmin[b] < e.tmin[a] {
            (b, a)
        } else {
            (a, b)
        };
        push(w, tris, n.child(far), e.tmin[far], stack, sp);
        return Some(n.child(near));
    }
    // The entered slots' keys, in slot order.
    let mut keys = [u64::MAX; WIDTH];
    let mut rest = bits;
    for key in keys.iter_mut().take(count) {
        let slot = rest.trailing_zeros();
        *key = order_key(e.tmin[slot as usize], slot);
        rest &= rest - 1;
    }
    let cx = |k: &mut [u64; WIDTH], i: usize, j: usize| {
        let (a, b) = (k[i], k[j]);
        k[i] = a.min(b);
        k[j] = a.max(b);
    };
    match count {
        3 => {
            cx(&mut keys, 0, 1);
            cx(&mut keys, 1, 2);
            cx(&mut keys, 0, 1);
        }
        4 => {
            cx(&mut keys, 0, 1);
            cx(&mut keys, 2, 3);
            cx(&mut keys, 0, 2);
            cx(&mut keys, 1, 3);
            cx(&mut keys, 1, 2);
        }
        _ => keys[..count].sort_unstable(),
    }
    // Nearest first in `keys`: the others pushed from the farthest, the nearest visited.
    for &key in keys[1..count].iter().rev() {
        let slot = key as u32 as usize;
        push(w, tris, n.child(slot), e.tmin[slot], stack, sp);
    }
    Some(n.child(keys[0] as u32 as usize))
}

/// Stacks child `c`, entered at distance `d`, and starts loading what it reads first, to be
/// there when the nearer children have been walked.
#[inline(always)]
fn push<P: Primitive>(
    w: &WideBvh,
    tris: &Blocks<P>,
    c: Child,
    d: f32,
    stack: &mut [MaybeUninit<(Child, f32)>; STACK],
    sp: &mut usize,
) {
    stack[*sp].write((c, d));
    *sp += 1;
    // Addresses only, computed without bounds checks: a prefetch reads nothing.
    if c.is_node() {
        prefetch_node(w.nodes.as_ptr().wrapping_add(c.word as usize));
    } else {
        let (start, end) = tris.span(c.records());
        prefetch_records(start, end);
    }
}

/// A key that orders as the entry distance `t` does (the float's bits made an unsigned
/// integer of the same order: negatives inverted, positives with the sign bit set), with the
/// slot below it, so that keys never tie and each names its slot.
#[inline(always)]
fn order_key(t: f32, slot: u32) -> u64 {
    let b = t.to_bits();
    let ordered = if b >> 31 != 0 { !b } else { b | 1 << 31 };
    (u64::from(ordered) << 32) | u64::from(slot)
}

/// Starts loading the cache line at `p` (any address: a prefetch never faults).
#[inline(always)]
fn prefetch_line(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults, and SSE is part of x86_64.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Starts loading the cache lines of the records from address `start` to `end` (a run, in
/// its blocks): the first [`PREFETCH_LINES`] and the last, without a loop (whose exit, at a
/// leaf's own length, is a branch the predictor misses). A prefetch past the records' end never
/// faults.
#[inline(always)]
fn prefetch_records(start: usize, end: usize) {
    for k in 0..PREFETCH_LINES {
        prefetch_line((start + 64 * k) as *const u8);
    }
    prefetch_line(end.wrapping_sub(1) as *const u8);
}

/// Lines of a stacked leaf's records prefetched from its start: a leaf averages about five
/// records of 48 bytes.
const PREFETCH_LINES: usize = 4;

/// Starts loading the first and the last cache line of the node at `n` (its first planes, and its
/// kinds and words).
#[inline(always)]
fn prefetch_node(n: *const WideNode) {
    let p = n as *const u8;
    prefetch_line(p);
    prefetch_line(p.wrapping_add(std::mem::offset_of!(WideNode, word) + 4 * (WIDTH - 1)));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Order keys order as the distances do, across signs, zeros and infinities.
    #[test]
    fn order_keys_order_as_the_distances() {
        let ts = [
            f32::NEG_INFINITY,
            -1e30,
            -2.5,
            -f32::MIN_POSITIVE,
            -0.0,
            0.0,
            1e-40,
            f32::MIN_POSITIVE,
            0.5,
            1.0,
            3e38,
            f32::INFINITY,
        ];
        for (i, &a) in ts.iter().enumerate() {
            for (j, &b) in ts.iter().enumerate() {
                let (ka, kb) = (order_key(a, 7), order_key(b, 0));
                assert_eq!(ka < kb, i < j, "{a} vs {b}");
                assert_eq!(order_key(a, i as u32) as u32, i as u32);
            }
        }
    }

    /// For every set of entered slots and random distances (ties among them), the walk goes to
    /// a nearest child and stacks the others farthest first, each with its own distance.
    #[test]
    fn children_are_visited_nearest_first_and_stacked_farthest_first() {
        let mut node = WideNode::EMPTY;
        for s in 0..WIDTH {
            node.word[s] = 100 + s as u32;
            node.kind[s] = 1;
        }
        let w = WideBvh {
            nodes: vec![node],
            root: Child::node(0),
        };
        let tris = Blocks::<crate::geometry::TriAccel>::with_capacity(0, "none").unwrap();
        let mut seed = 1u32;
        for bits in 0..1u32 << WIDTH {
            for ties in [false, true] {
                let mut e = Entered {
                    bits,
                    tmin: [0.0; WIDTH],
                };
                for t in &mut e.tmin {
                    seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
                    let x = (seed >> 8) as f32 / (1 << 24) as f32 - 0.25;
                    *t = if ties { (x * 4.0).round() } else { x };
                }
                let mut stack = [MaybeUninit::<(Child, f32)>::uninit(); STACK];
                let mut sp = 0;
                // Occlusion: every entered child once, each with its own distance.
                let mut any_sp = 0;
                let mut any_stack = [MaybeUninit::<(Child, f32)>::uninit(); STACK];
                if let Some(c) = order::<_, true>(&w, &tris, &node, &e, &mut any_stack, &mut any_sp)
                {
                    let mut seen = 1u32 << (c.word - 100);
                    for x in &any_stack[..any_sp] {
                        // SAFETY: the first `any_sp` entries were written.
                        let (c, d) = unsafe { x.assume_init() };
                        assert_eq!(d, e.tmin[(c.word - 100) as usize]);
                        seen |= 1 << (c.word - 100);
                    }
                    assert_eq!((seen, any_sp + 1), (bits, bits.count_ones() as usize));
                }
                let next = order::<_, false>(&w, &tris, &node, &e, &mut stack, &mut sp);
                if bits == 0 {
                    assert!(next.is_none());
                    continue;
                }
                let next = next.unwrap();
                let slot = (next.word - 100) as usize;
                assert!(bits & 1 << slot != 0);
                // SAFETY: the first `sp` entries were written.
                let pushed: Vec<(Child, f32)> = stack[..sp]
                    .iter()
                    .map(|x| unsafe { x.assume_init() })
                    .collect();
                assert_eq!(sp + 1, bits.count_ones() as usize);
                let mut seen = 1u32 << slot;
                let mut last = f32::INFINITY;
                for &(c, d) in &pushed {
                    let s = (c.word - 100) as usize;
                    assert_eq!(d, e.tmin[s]);
                    assert!(d <= last && e.tmin[slot] <= d, "{bits:b} {e:?}", e = e.tmin);
                    last = d;
                    seen |= 1 << s;
                }
                assert_eq!(seen, bits);
            }
        }
    }

    /// An unused slot's empty box is entered by no ray of the domain, in either form of the box
    /// test: direction components from zero and subnormal to the domain's largest, origins at
    /// its edges, `t` ranges that start below zero and end at infinity.
    #[test]
    fn no_ray_enters_an_unused_slot() {
        let node = WideNode::new(
            &[crate::geometry::Aabb {
                min: glam::Vec3::splat(-1.0),
                max: glam::Vec3::splat(1.0),
            }],
            &[Child::leaf(0, 1)],
        );
        let big = Ray::MAX_COMPONENT;
        let dirs = [0.0, 1e-45, 1e-38, Ray::MIN_DIRECTION, 1e-3, 1.0, 3e9, big];
        let orgs = [0.0, 1e-45, 0.5, 1.0, 1e30, big];
        let ts = [
            (0.0, f32::INFINITY),
            (-f32::INFINITY, f32::INFINITY),
            (-1e30, 0.0),
            (1.0, 1e30),
            (0.0, 0.0),
        ];
        let signed = |v: &[f32]| -> Vec<f32> { v.iter().flat_map(|&c| [c, -c]).collect() };
        let (dirs, orgs) = (signed(&dirs), signed(&orgs));
        let mut tested = [0usize; 2];
        fn pick<T: Copy>(rng: &mut u32, v: &[T]) -> T {
            *rng ^= *rng << 13;
            *rng ^= *rng >> 17;
            *rng ^= *rng << 5;
            v[*rng as usize % v.len()]
        }
        let mut rng = 0x2545_F491u32;
        for _ in 0..200_000 {
            let (tnear, tfar) = pick(&mut rng, &ts);
            let ray = Ray {
                org: [0; 3].map(|_| pick(&mut rng, &orgs)),
                tnear,
                dir: [0; 3].map(|_| pick(&mut rng, &dirs)),
                tfar,
            };
            if !ray.is_valid() {
                continue;
            }
            let br = BoxRay::new(&ray);
            // SAFETY: the scalar lanes need no particular CPU, and one divides eight.
            let bits = unsafe {
                if br.plain {
                    enter::<f32, true>(&node, &br, &BoxLanes::new::<true>(&br, tfar)).bits
                } else {
                    enter::<f32, false>(&node, &br, &BoxLanes::new::<false>(&br, tfar)).bits
                }
            };
            assert_eq!(bits & !1, 0, "{ray:?}");
            tested[br.plain as usize] += 1;
        }
        assert!(tested.iter().all(|&n| n > 1000), "{tested:?}");
    }

    /// A stacked child whose box starts beyond the closest hit by less than the box test's
    /// slack is still visited, as it would be were it the nearest child: here it holds a tie of
    /// lower record index (two copies of one triangle), which must win. The box is drawn
    /// tighter than a build would draw it, so that its entry lands in that slack.
    #[test]
    fn a_box_within_the_slack_beyond_the_hit_is_visited_stacked_too() {
        use crate::geometry::{Aabb, TriAccel};
        use crate::traverse::hooks::NoHooks;
        use glam::Vec3;
        let corners = [
            Vec3::new(-1.0, -1.0, 2.0),
            Vec3::new(1.0, -1.0, 2.0),
            Vec3::new(0.0, 1.0, 2.0),
        ];
        // Copies of one triangle in two blocks of four (a leaf starts a block).
        let tris: Vec<TriAccel> = (0..8)
            .map(|prim| TriAccel::new(corners, prim, 0).unwrap())
            .collect();
        let blocks = Blocks::from_records(&tris).unwrap();
        let slab = |z0: f32| Aabb {
            min: Vec3::new(-1.0, -1.0, z0),
            max: Vec3::new(1.0, 1.0, 3.0),
        };
        // Record 4 in a box entered at 1; record 0 in one entered 6 ulps beyond the hit at 2,
        // which the slack widens back to 2 ulps beyond it, less than the 4 the far end gets.
        let late = 2.0 + 6.0 * 2.0 * f32::EPSILON;
        let node = WideNode::new(
            &[slab(1.0), slab(late)],
            &[Child::leaf(4, 1), Child::leaf(0, 1)],
        );
        let w = WideBvh {
            nodes: vec![node],
            root: Child::node(0),
        };
        let cx = Context {
            meshes: &[],
            bounds: Aabb::from_points(&corners),
            axis_aligned_path: false,
        };
        for dir in [[0.0, 0.0, 1.0], [1e-3, 2e-3, 1.0]] {
            let ray = Ray::new([0.0; 3], dir);
            let hit = trace::<TriAccel, NoHooks, false>(&w, &blocks, &ray, &cx, NoHooks);
            let (t, _, _, id) = hit.expect("a hit");
            assert_eq!(id, 0, "the lower record of the tie, at t = {t}");
            assert!(t < late * (1.0 - SLACK), "{t}: not a test of the slack");
        }
    }
}
