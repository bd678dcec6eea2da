//! Single-ray traversal: front to back with a small stack, early exit at the first leaf whose
//! interval ends beyond the closest hit.

use crate::kdtree::{KdTree, MAX_DEPTH_LIMIT};
use crate::kernels::{Blocks, Context, NO_HIT, Primitive};
use crate::ray::Ray;
use crate::traverse::{SingleRay, hooks::Hooks, stats};
use glam::Vec3;
use std::mem::MaybeUninit;

/// A single ray's closest hit: `(t, u, v, record index)`, or `None`.
/// With `ANY`, stops at the first hit found (occlusion); `t`, `u`, `v` are then that hit's.
/// An invalid ray ([`Ray::is_valid`]) misses. `hooks` are asked before each hit is taken.
///
/// Not inlined: its stack frame (the kd stack) would be set up by every single-ray call,
/// whichever structure it walks.
#[inline(never)]
pub fn trace<P: Primitive, H: Hooks, const ANY: bool>(
    tree: &KdTree,
    tris: &Blocks<P>,
    ray: &Ray,
    cx: &Context<'_>,
    hooks: H,
) -> Option<(f32, f32, f32, u32)> {
    // Read once, a field at a time (`Ray::load`): the caller has likely just written it.
    let ray = &ray.load();
    if !ray.is_valid() {
        return None;
    }
    let org = Vec3::from(ray.org);
    let dir = Vec3::from(ray.dir);
    let inv = dir.recip();
    // Distances end at T_LIMIT (the ray is valid: tfar is not NaN). The interval is widened
    // before it is found empty: a long ray's box distances round by more than a small scene's
    // hit margin, and a ray through a triangle at its box's face may compute an empty one.
    let (tmin, tmax) = tree
        .bounds
        .slabs(org, inv, ray.tnear, ray.tfar.min(T_LIMIT));
    let (mut tmin, mut tmax) = (widen_down(tmin), widen_up(tmax));
    // Empty (or NaN): a miss.
    (tmin <= tmax).then_some(())?;
    // The interval widened once more, for the split decisions (see below).
    let (mut tmin_lo, mut tmax_hi) = (widen_down(tmin), widen_up(tmax));
    let mut r = SingleRay::<P, H>::new(ray, hooks);
    // Not zeroed: a ray that meets the scene box would otherwise start with a 780-byte memset.
    let mut stack = [MaybeUninit::<(u32, f32, f32)>::uninit(); MAX_DEPTH_LIMIT as usize + 1];
    let mut sp = 0usize;
    let mut node = 0usize;
    let mut ordered = true;
    stats::bump(|s| s.single_rays += 1);
    loop {
        stats::bump(|s| s.single_nodes += 1);
        let n = tree.nodes[node];
        if !n.is_leaf() {
            let a = n.axis();
            let split = n.split();
            let t = (split - org[a]) * inv[a];
            // The child the ray is in at lower t. Deciding on the sign of inv (not of dir) keeps
            // a zero component consistent with t = ±inf below.
            let below_first = inv[a] >= 0.0;
            let (first, second) = if below_first {
                (n.first_child(), n.first_child() + 1)
            } else {
                (n.first_child() + 1, n.first_child())
            };
            // The rounded distance may be a few ulps off the true crossing: a cell is skipped
            // only when it is out of reach by more than that, so no cell holding a hit is lost.
            // The slack is applied to the interval (updated where it changes), not to `t`, so
            // that the packet traversal keeps it off its per-node chain of operations; this
            // code makes the same decisions bit for bit.
            if t > tmax_hi {
                node = first;
            } else if t < tmin_lo {
                node = second;
            } else if t.is_nan() {
                // Origin on the plane and the ray parallel to it: it lies in the plane, and
                // triangles touching the plane may sit on either side. Both children see the
                // same interval, so the stack is no longer front to back.
                ordered = false;
                stack[sp].write((second as u32, tmin, tmax));
                sp += 1;
                node = first;
            } else {
                // Clamped to the current interval, exactly as the packet traversal does.
                let (t_lo, t_hi) = (widen_down(t), widen_up(t));
                stack[sp].write((second as u32, t_lo.max(tmin), tmax));
                sp += 1;
                node = first;
                tmax = t_hi.min(tmax);
                tmax_hi = widen_up(tmax);
            }
            continue;
        }
        stats::bump(|s| s.single_leaves += 1);
        if r.test::<ANY>(n.prims(&tree.refs).iter().copied(), tris, cx) {
            return r.result();
        }
        // Stacked cells start no earlier than the current one ends, less the slack of the
        // widened bounds (up to 2 slacks), so a hit before that ends the walk, as it ends a
        // packet lane. Within the slack the stack is not front to back: where a ray crosses
        // several planes at one point (a vertex in split planes) a cell pushed later may start
        // a few ulps after one pushed before it. Cells starting beyond the hit are therefore
        // skipped, not taken as the end; one starting exactly at the hit is still visited, it
        // may hold a tie of lower index. A ray lying in a split plane breaks the order too.
        if ordered && r.hit.id != NO_HIT && r.hit.t < widen_by(tmax, -3.0 * SLACK) {
            break;
        }
        if sp == 0 {
            break;
        }
        sp -= 1;
        // SAFETY: every entry below `sp` was written by a push.
        let (nd, lo, hi) = unsafe { stack[sp].assume_init() };
        if r.hit.id != NO_HIT && lo > r.hit.t {
            continue;
        }
        node = nd as usize;
        tmin = lo;
        tmax = hi.min(r.hit.t);
        (tmin_lo, tmax_hi) = (widen_down(tmin), widen_up(tmax));
    }
    r.result()
}

/// Farthest distance a traversal reaches: a little below `f32::MAX`, so that the interval's
/// end stays finite when widened (twice) by [`SLACK`]. An end widened to infinity let crossings
/// that overflow to infinity (a direction component whose reciprocal overflows) count as inside
/// the interval, and the packet and single-ray walks then disagreed about such cells.
pub const T_LIMIT: f32 = f32::MAX * (1.0 - 16.0 * f32::EPSILON);

/// Relative slack of the traversal's interval bounds: 4 ulps, more than the rounding of a split
/// distance `(split - org) * (1 / dir)` (three roundings of half an ulp each).
pub const SLACK: f32 = 4.0 * f32::EPSILON;

/// `t` moved toward -inf by [`SLACK`] (relative). Multiplied, not offset: `±inf` (a ray parallel
/// to a plane) stays itself instead of becoming `inf - inf = NaN`.
#[inline(always)]
pub fn widen_down(t: f32) -> f32 {
    if t < 0.0 {
        t * (1.0 + SLACK)
    } else {
        t * (1.0 - SLACK)
    }
}

/// `t + f |t|`: `t` moved by the relative slack `f` (toward -inf when `f` is negative), as the
/// packet traversal's `widen`.
#[inline(always)]
fn widen_by(t: f32, f: f32) -> f32 {
    if t < 0.0 {
        t * (1.0 - f)
    } else {
        t * (1.0 + f)
    }
}

/// `t` moved toward +inf by [`SLACK`] (relative); `±inf` stays itself.
#[inline(always)]
pub fn widen_up(t: f32) -> f32 {
    if t < 0.0 {
        t * (1.0 - SLACK)
    } else {
        t * (1.0 + SLACK)
    }
}
