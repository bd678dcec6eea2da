//! The FAST build: a binned SAH kd-tree (Shevtsov, Soupikov and Kapustin 2007, "Highly parallel
//! fast kd-tree construction for interactive ray tracing of dynamic scenes"), with the hybrid
//! others use near the leaves. Same nodes, references and cost model as the exact build
//! ([`super::build`]), so every traversal path and intersector works on its trees unchanged.
//! The HIGH build's upper levels are this build too: there nodes of at most
//! [`super::build::EXACT_SUBTREE`] triangles are handed to the exact algorithm instead.
//!
//! - A node of more than [`EXACT_BELOW`] triangles counts, per axis, where its triangles' boxes
//!   start and end in [`BINS`] bins (fewer in smaller nodes) over the extent they occupy, and
//!   weighs the SAH at the bin boundaries, plus the two planes that cut off the empty space on
//!   each side exactly.
//! - A smaller node sorts its boxes' bounds and sweeps every plane, as the exact build does.
//! - Triangles are placed by their hit boxes, as in the exact build. A straddler's box is cut
//!   at the plane and intersected with the hit box of the part of the triangle on that side of
//!   it (and within the margin beyond it): clipping against the one new plane (f64, rounded outward)
//!   where the exact build clips against the whole voxel. Over the splits above a node this
//!   comes close to the exact build's "perfect splits" (a sliver or a needle is nearly a
//!   segment, which one plane at a time clips exactly) for less time; without clipping the
//!   trees cost clearly more by the SAH, most on needles (the README's "Build quality").
//! - Parallel from the root: a node of more than [`PAR_PRIMS`] triangles bins and partitions
//!   them in chunks on all threads, and subtrees of more than [`PAR_SUBTREE`] are built in
//!   parallel; below that a subtree runs on one thread over one stack of triangle slots,
//!   without an allocation per node.
//!
//! Deterministic: chunks are fixed-size and merged in order, ties go to the first candidate
//! (axis 0, 1, 2, low to high), parallel subtrees are laid out as a sequential build lays them
//! out; the tree is the same whatever the thread count. The reference budget
//! ([`super::KdBuildParams::reference_budget`]) bounds it as it bounds the exact build.

use super::build::{
    Candidates, Ctx, Out, SHARE_TOTAL, Split, area64, check_count, children, emit_leaf,
    exact_subtree, finish, root_budget, split_budget, sweep,
};
use super::clip::split_boxes;
use super::event;
use super::{KdBuildParams, KdNode, KdTree, Progress};
use crate::error::{Error, Result, try_vec};
use crate::geometry::{Aabb, aabb::bin_index};
use crate::kernels::primitive::{hit_box, hit_margin};
use glam::Vec3;
use rayon::prelude::*;

/// Bins per axis in nodes of more than 256 triangles (16 above 64, 8 above [`EXACT_BELOW`]:
/// fewer candidates where there are fewer triangles to weigh).
pub(super) const BINS: usize = 32;

/// Nodes of at most this many triangles sweep every plane of their boxes instead of binning.
pub(super) const EXACT_BELOW: usize = 8;

/// In the HIGH build, a node whose binned split duplicates more than `1 / DUPLICATED_FOR_EXACT`
/// of its triangles is handed to the exact algorithm instead.
const DUPLICATED_FOR_EXACT: usize = 32;

/// Nodes of more triangles than this bin and partition in parallel chunks.
const PAR_PRIMS: usize = 16 * 1024;

/// Triangles per chunk of the parallel passes.
const CHUNK: usize = 4096;

/// Subtrees of more triangles than this are built in parallel, each child with its own lists.
const PAR_SUBTREE: usize = 2048;

/// A triangle in a node: its (clipped) box and its index.
#[derive(Clone, Copy, Debug)]
struct Prim {
    b: Aabb,
    id: u32,
}

/// A node to build, with lists of its own (the parallel part of the tree).
struct Set {
    vox: Aabb,
    /// Union of the boxes (inside `vox`).
    tight: Aabb,
    prims: Vec<Prim>,
    share: u64,
    budget: u64,
}

/// What a node is, apart from its triangles.
#[derive(Clone, Copy)]
struct Meta {
    vox: Aabb,
    tight: Aabb,
    share: u64,
    budget: u64,
}

/// Builds a kd-tree over `tris` (all valid) with the binned build; leaves reference them by
/// index, as [`super::build()`]'s do.
pub fn build_fast(
    tris: &[[Vec3; 3]],
    params: &KdBuildParams,
    progress: &Progress,
) -> Result<KdTree> {
    build_binned(tris, params, progress, 0)
}

/// The binned build, nodes of at most `exact_subtree` triangles (0: none) built by the exact
/// algorithm ([`exact_subtree`]): the exact build's upper levels.
pub(super) fn build_binned(
    tris: &[[Vec3; 3]],
    params: &KdBuildParams,
    progress: &Progress,
    exact_subtree: usize,
) -> Result<KdTree> {
    if tris.is_empty() {
        progress.report(1.0);
        return Ok(KdTree::empty());
    }
    check_count(tris.len())?;
    let mut ctx = Ctx::new(tris, params, progress);
    ctx.exact_subtree = exact_subtree;
    let n = tris.len();
    let mut prims = try_vec::<Prim>(n, "kd-tree triangle lists")?;
    prims.par_extend(tris.par_iter().enumerate().map(|(i, t)| Prim {
        b: hit_box(t),
        id: i as u32,
    }));
    let bounds = prims
        .par_chunks(CHUNK)
        .map(|c| c.iter().fold(Aabb::EMPTY, |a, p| a.union(p.b)))
        .reduce(|| Aabb::EMPTY, Aabb::union);
    let root = Set {
        vox: bounds,
        tight: bounds,
        prims,
        share: SHARE_TOTAL,
        budget: root_budget(params, n),
    };
    finish(bounds, progress, |out| node(&ctx, root, 0, out))
}

/// A node with lists of its own: parallel passes when large, then parallel subtrees; a subtree
/// small enough goes to [`small`].
fn node(ctx: &Ctx, s: Set, depth: u32, out: &mut Out) -> Result<(KdNode, f64)> {
    let n = s.prims.len();
    let meta = Meta {
        vox: s.vox,
        tight: s.tight,
        share: s.share,
        budget: s.budget,
    };
    if n <= ctx.exact_subtree {
        return hand_off(ctx, s, depth, out);
    }
    // The exact build's upper levels stay here down to its subtrees.
    if n <= PAR_SUBTREE && ctx.exact_subtree == 0 {
        let mut stack = try_vec::<Prim>(3 * n + 64, "kd-tree triangle lists")?;
        stack.extend_from_slice(&s.prims);
        drop(s);
        // Progress once for the whole subtree: its leaves report nothing (a shared counter
        // written by every leaf of two threads costs more than the rest of a small leaf).
        let quiet = Meta { share: 0, ..meta };
        let r = small(ctx, &mut stack, 0, quiet, depth, out);
        ctx.report(meta.share);
        return r;
    }
    let Some(split) = find_split(ctx, &s.prims, &meta, depth) else {
        if ctx.exact_subtree > 0 {
            return hand_off(ctx, s, depth, out);
        }
        return emit_leaf(ctx, &ids(&s.prims)?, &s.vox, s.share, depth, out);
    };
    let Some((l, r)) = partition_owned(ctx, &s, &split)? else {
        return emit_leaf(ctx, &ids(&s.prims)?, &s.vox, s.share, depth, out);
    };
    // Where a bin-boundary plane cuts many triangles (fans, needles, triangles crossing in
    // one place), the cheap splits are at planes between the bins' boundaries, which the
    // exact algorithm finds and binning misses.
    if ctx.exact_subtree > 0 && l.prims.len() + r.prims.len() > n + n / DUPLICATED_FOR_EXACT {
        drop((l, r));
        return hand_off(ctx, s, depth, out);
    }
    drop(s);
    let here = ctx.costs.kt * area64(&meta.vox);
    let (c, sub) = children(ctx, l, r, depth, true, out, node)?;
    Ok((KdNode::inner(split.axis, split.pos, c as u32), here + sub))
}

/// The subtree of `s` built by the exact algorithm, from its triangles in ascending order.
fn hand_off(ctx: &Ctx, mut s: Set, depth: u32, out: &mut Out) -> Result<(KdNode, f64)> {
    s.prims.sort_unstable_by_key(|p| p.id);
    let mut boxes = try_vec::<Aabb>(s.prims.len(), "kd-tree straddlers")?;
    boxes.extend(s.prims.iter().map(|p| p.b));
    let ids = ids(&s.prims)?;
    let (vox, share, budget) = (s.vox, s.share, s.budget);
    drop(s);
    exact_subtree(ctx, vox, ids, &boxes, share, budget, depth, out)
}

fn ids(prims: &[Prim]) -> Result<Vec<u32>> {
    let mut v = try_vec::<u32>(prims.len(), "kd-tree references")?;
    v.extend(prims.iter().map(|p| p.id));
    Ok(v)
}

/// A node whose triangles are `stack[at..]`, on one thread: each node pushes its children's
/// triangles (right, then left) above its own and truncates them when they are built.
fn small(
    ctx: &Ctx,
    stack: &mut Vec<Prim>,
    at: usize,
    m: Meta,
    depth: u32,
    out: &mut Out,
) -> Result<(KdNode, f64)> {
    let leaf = |stack: &Vec<Prim>, out: &mut Out| {
        let mut ids = [0u32; 64];
        let p = &stack[at..];
        if p.len() <= ids.len() {
            for (d, s) in ids.iter_mut().zip(p) {
                *d = s.id;
            }
            emit_leaf(ctx, &ids[..p.len()], &m.vox, m.share, depth, out)
        } else {
            emit_leaf(ctx, &self::ids(p)?, &m.vox, m.share, depth, out)
        }
    };
    let Some(split) = find_split(ctx, &stack[at..], &m, depth) else {
        return leaf(stack, out);
    };
    let top = stack.len();
    let Some((ml, mr, nl)) = partition_onto(ctx, stack, at, &m, &split)? else {
        stack.truncate(top);
        return leaf(stack, out);
    };
    // stack[top..top + nr] is the right child, stack[top + nr..] the left one.
    let nr = stack.len() - top - nl;
    let here = ctx.costs.kt * area64(&m.vox);
    let c = out.push_pair()?;
    let (ln, lc) = small(ctx, stack, top + nr, ml, depth + 1, out)?;
    stack.truncate(top + nr);
    out.set(c, ln);
    let (rn, rc) = small(ctx, stack, top, mr, depth + 1, out)?;
    stack.truncate(top);
    out.set(c + 1, rn);
    Ok((
        KdNode::inner(split.axis, split.pos, c as u32),
        here + lc + rc,
    ))
}

/// The split to make in a node holding `prims`, or `None` for a leaf.
fn find_split(ctx: &Ctx, prims: &[Prim], m: &Meta, depth: u32) -> Option<Split> {
    let n = prims.len();
    let area = area64(&m.vox);
    // A voxel of zero area (flat on two axes) cannot be weighed by the SAH.
    if n == 0 || depth >= ctx.max_depth || area <= 0.0 || !area.is_finite() {
        return None;
    }
    // Children may hold this many references between them (n_l + n_r <= 2n always).
    let max_refs = m.budget.min(2 * n as u64) as usize;
    let want_reducing = n > ctx.max_leaf_size;
    let c = if n <= EXACT_BELOW {
        exact_candidates(ctx, prims, m, max_refs, area, want_reducing)
    } else if n <= 64 {
        binned_candidates::<8>(ctx, prims, m, max_refs, area, want_reducing)
    } else if n <= 256 {
        binned_candidates::<16>(ctx, prims, m, max_refs, area, want_reducing)
    } else {
        binned_candidates::<BINS>(ctx, prims, m, max_refs, area, want_reducing)
    };
    c.choose(ctx, n)
}

/// Every plane of the boxes, through the exact build's sweep.
fn exact_candidates(
    ctx: &Ctx,
    prims: &[Prim],
    m: &Meta,
    max_refs: usize,
    area: f64,
    want_reducing: bool,
) -> Candidates {
    let n = prims.len();
    let mut c = Candidates::default();
    let mut buf = [0u64; 2 * EXACT_BELOW];
    for a in 0..3 {
        let mut k = 0;
        for p in prims {
            let (lo, hi) = (p.b.min[a], p.b.max[a]);
            if lo == hi {
                buf[k] = event::make(lo, event::PLANAR, 0);
                k += 1;
            } else {
                buf[k] = event::make(lo, event::START, 0);
                buf[k + 1] = event::make(hi, event::END, 0);
                k += 2;
            }
        }
        let e = &mut buf[..k];
        e.sort_unstable();
        c = c.merge(sweep(
            e,
            a,
            n,
            max_refs,
            &m.vox,
            &ctx.costs,
            1.0 / area,
            want_reducing,
        ));
    }
    c
}

/// Per axis, how many boxes start and end in each bin.
#[derive(Clone, Copy)]
struct Bins<const B: usize> {
    start: [[u32; B]; 3],
    end: [[u32; B]; 3],
}

impl<const B: usize> Bins<B> {
    const NONE: Bins<B> = Bins {
        start: [[0; B]; 3],
        end: [[0; B]; 3],
    };

    fn add(mut self, o: &Bins<B>) -> Bins<B> {
        for a in 0..3 {
            for k in 0..B {
                self.start[a][k] += o.start[a][k];
                self.end[a][k] += o.end[a][k];
            }
        }
        self
    }
}

/// The binned SAH: bin boundaries over the occupied extent, and the two empty-space cuts.
fn binned_candidates<const B: usize>(
    ctx: &Ctx,
    prims: &[Prim],
    m: &Meta,
    max_refs: usize,
    area: f64,
    want_reducing: bool,
) -> Candidates {
    let n = prims.len();
    let t = &m.tight;
    let ext = t.max - t.min;
    // Bins per unit length, 0 on an axis the boxes do not extend along (nothing to bin there).
    let scale = Vec3::from_array(std::array::from_fn(|a| {
        let s = B as f32 / ext[a];
        if ext[a] > 0.0 && s.is_finite() {
            s
        } else {
            0.0
        }
    }));
    let lo = t.min;
    let bin = |p: &Prim, bins: &mut Bins<B>| {
        let i = ((p.b.min - lo) * scale).to_array();
        let j = ((p.b.max - lo) * scale).to_array();
        for a in 0..3 {
            bins.start[a][bin_index::<B>(i[a])] += 1;
            bins.end[a][bin_index::<B>(j[a])] += 1;
        }
    };
    let bins = if n > PAR_PRIMS {
        prims
            .par_chunks(CHUNK)
            .map(|c| {
                let mut b = Bins::NONE;
                c.iter().for_each(|p| bin(p, &mut b));
                b
            })
            .reduce(|| Bins::NONE, |x, y| x.add(&y))
    } else {
        let mut b = Bins::NONE;
        prims.iter().for_each(|p| bin(p, &mut b));
        b
    };

    let c = &ctx.costs;
    let v = &m.vox;
    let scale_cost = 2.0 * c.ki / area;
    let mut out = Candidates::default();
    let mut best = f64::INFINITY;
    let mut best_red = f64::INFINITY;
    for a in 0..3 {
        let (vlo, vhi) = (v.min[a] as f64, v.max[a] as f64);
        let (u, w) = ((a + 1) % 3, (a + 2) % 3);
        let eu = v.max[u] as f64 - v.min[u] as f64;
        let ew = v.max[w] as f64 - v.min[w] as f64;
        let (ab, apb) = (eu * ew, eu + ew);
        let mut eval = |pos: f32, nl: usize, nr: usize, planar_left: bool| {
            // Strictly inside the voxel: both children are smaller than the node.
            if !(pos > v.min[a] && pos < v.max[a]) || nl + nr > max_refs {
                return;
            }
            let (wl, wr) = (pos as f64 - vlo, vhi - pos as f64);
            let mut cost =
                c.kt + scale_cost * ((ab + apb * wl) * nl as f64 + (ab + apb * wr) * nr as f64);
            if nl == 0 || nr == 0 {
                cost *= c.empty_factor;
            }
            let s = Split {
                axis: a,
                pos,
                planar_left,
                cost,
            };
            if cost < best {
                best = cost;
                out.best = Some(s);
            }
            if want_reducing && nl < n && nr < n && cost < best_red {
                best_red = cost;
                out.reducing = Some(s);
            }
        };
        // The empty space below the boxes; triangles lying in the plane go right, with the rest.
        eval(t.min[a], 0, n, false);
        if scale[a] > 0.0 {
            let (mut nl, mut nr) = (0usize, n);
            let step = ext[a] / B as f32;
            for k in 1..B {
                nl += bins.start[a][k - 1] as usize;
                nr -= bins.end[a][k - 1] as usize;
                // A box flat at the boundary lands in the bin above it, and goes right.
                eval(t.min[a] + step * k as f32, nl, nr, false);
            }
        }
        // The empty space above; triangles in the plane go left.
        eval(t.max[a], n, 0, true);
    }
    out
}

const LEFT: u8 = 1;
const RIGHT: u8 = 2;

/// Which children a box goes to (the exact build's classification, on boxes).
#[inline(always)]
fn side(b: &Aabb, s: &Split) -> u8 {
    // Through the arrays: glam's `Index` on a runtime axis is a branch per access.
    let (lo, hi) = (
        AsRef::<[f32; 3]>::as_ref(&b.min)[s.axis],
        AsRef::<[f32; 3]>::as_ref(&b.max)[s.axis],
    );
    let flat_here = lo == s.pos && hi == s.pos;
    let l = lo < s.pos || (flat_here && s.planar_left);
    let r = hi > s.pos || (flat_here && !s.planar_left);
    (l as u8) | ((r as u8) << 1)
}

/// The two children's voxels.
fn child_voxels(v: &Aabb, s: &Split) -> (Aabb, Aabb) {
    let (mut l, mut r) = (*v, *v);
    l.max[s.axis] = s.pos;
    r.min[s.axis] = s.pos;
    (l, r)
}

/// A straddler's boxes in the two children: its (hit) box cut at the plane, and intersected
/// with the hit box of the part of the triangle on each side of the plane (the part within the
/// margin beyond the plane included).
#[inline]
fn cut(ctx: &Ctx, p: &Prim, s: &Split, vl: &Aabb, vr: &Aabb) -> (Aabb, Aabb) {
    let bl = p.b.intersection(*vl);
    let br = p.b.intersection(*vr);
    let tri = &ctx.tris[p.id as usize];
    let m = hit_margin(&Aabb::from_points(tri));
    let hl = split_boxes(tri, s.axis, s.pos + m).0;
    let hr = split_boxes(tri, s.axis, s.pos - m).1;
    let cl = hl.map_or(bl, |c| c.grown(m).intersection(bl));
    let cr = hr.map_or(br, |c| c.grown(m).intersection(br));
    // In exact arithmetic a straddler always overlaps both children; if rounding loses it,
    // keep the cut box (never drop a triangle).
    (
        if cl.is_empty() { bl } else { cl },
        if cr.is_empty() { br } else { cr },
    )
}

/// The children of `m`'s node, split by `s` and proportioned by their triangle counts.
fn metas(m: &Meta, s: &Split, nl: usize, nr: usize, tl: Aabb, tr: Aabb) -> (Meta, Meta) {
    let (vl, vr) = child_voxels(&m.vox, s);
    let share_l = (m.share as u128 * nl as u128 / (nl + nr) as u128) as u64;
    let (bl, br) = split_budget(m.budget, nl, nr);
    (
        Meta {
            vox: vl,
            tight: tl,
            share: share_l,
            budget: bl,
        },
        Meta {
            vox: vr,
            tight: tr,
            share: m.share - share_l,
            budget: br,
        },
    )
}

/// Partitions a node's own lists into two new ones, in parallel chunks when large. `None`
/// when the children would hold more references than the node's budget (the bins' counts
/// are estimates; this count is exact).
fn partition_owned(ctx: &Ctx, s: &Set, split: &Split) -> Result<Option<(Set, Set)>> {
    let n = s.prims.len();
    let par = n > PAR_PRIMS;
    let count = |c: &[Prim]| {
        c.iter().fold((0usize, 0usize), |(l, r), p| {
            let sd = side(&p.b, split);
            (l + (sd & LEFT) as usize, r + (sd >> 1) as usize)
        })
    };
    let (nl, nr) = if par {
        s.prims
            .par_chunks(CHUNK)
            .map(count)
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    } else {
        count(&s.prims)
    };
    if (nl + nr) as u64 > s.budget {
        return Ok(None);
    }
    let meta = Meta {
        vox: s.vox,
        tight: s.tight,
        share: s.share,
        budget: s.budget,
    };
    let (vl, vr) = child_voxels(&s.vox, split);
    let mut left = try_vec::<Prim>(nl, "kd-tree triangle lists")?;
    let mut right = try_vec::<Prim>(nr, "kd-tree triangle lists")?;
    let fill = |c: &[Prim], left: &mut Vec<Prim>, right: &mut Vec<Prim>| {
        let (mut tl, mut tr) = (Aabb::EMPTY, Aabb::EMPTY);
        for p in c {
            match side(&p.b, split) {
                LEFT => {
                    left.push(*p);
                    tl = tl.union(p.b);
                }
                RIGHT => {
                    right.push(*p);
                    tr = tr.union(p.b);
                }
                _ => {
                    let (bl, br) = cut(ctx, p, split, &vl, &vr);
                    left.push(Prim { b: bl, id: p.id });
                    right.push(Prim { b: br, id: p.id });
                    tl = tl.union(bl);
                    tr = tr.union(br);
                }
            }
        }
        (tl, tr)
    };
    let (tl, tr) = if par {
        // Each chunk fills lists of its own; they are joined in order (the tree does not depend
        // on the thread count).
        type Part = (Vec<Prim>, Vec<Prim>, Aabb, Aabb);
        let parts: Vec<Result<Part>> = s
            .prims
            .par_chunks(CHUNK)
            .map(|c| {
                let (cl, cr) = count(c);
                let mut l = try_vec::<Prim>(cl, "kd-tree triangle lists")?;
                let mut r = try_vec::<Prim>(cr, "kd-tree triangle lists")?;
                let (tl, tr) = fill(c, &mut l, &mut r);
                Ok((l, r, tl, tr))
            })
            .collect();
        let (mut tl, mut tr) = (Aabb::EMPTY, Aabb::EMPTY);
        for p in parts {
            let (l, r, a, b) = p?;
            left.extend_from_slice(&l);
            right.extend_from_slice(&r);
            tl = tl.union(a);
            tr = tr.union(b);
        }
        (tl, tr)
    } else {
        fill(&s.prims, &mut left, &mut right)
    };
    let (ml, mr) = metas(&meta, split, nl, nr, tl, tr);
    let set = |m: Meta, prims: Vec<Prim>| Set {
        vox: m.vox,
        tight: m.tight,
        prims,
        share: m.share,
        budget: m.budget,
    };
    Ok(Some((set(ml, left), set(mr, right))))
}

/// Pushes the children of the node `stack[at..]` onto the stack: the right child's triangles,
/// then the left one's. Returns their descriptions and the left child's count, or `None` when
/// they would hold more references than the budget (the caller truncates what was pushed).
fn partition_onto(
    ctx: &Ctx,
    stack: &mut Vec<Prim>,
    at: usize,
    m: &Meta,
    split: &Split,
) -> Result<Option<(Meta, Meta, usize)>> {
    let top = stack.len();
    let (mut nl, mut nr) = (0usize, 0usize);
    for p in &stack[at..top] {
        let sd = side(&p.b, split);
        nl += (sd & LEFT) as usize;
        nr += (sd >> 1) as usize;
    }
    if (nl + nr) as u64 > m.budget {
        return Ok(None);
    }
    stack
        .try_reserve(nl + nr)
        .map_err(|_| Error::out_of_memory("kd-tree triangle lists"))?;
    let (vl, vr) = child_voxels(&m.vox, split);
    let (mut tl, mut tr) = (Aabb::EMPTY, Aabb::EMPTY);
    // Right child first, then left: the left one is built first and sits on top.
    stack.resize(
        top + nl + nr,
        Prim {
            b: Aabb::EMPTY,
            id: 0,
        },
    );
    let (src, dst) = stack.split_at_mut(top);
    let (dr, dl) = dst.split_at_mut(nr);
    let (mut il, mut ir) = (0, 0);
    for p in &src[at..] {
        match side(&p.b, split) {
            LEFT => {
                dl[il] = *p;
                il += 1;
                tl = tl.union(p.b);
            }
            RIGHT => {
                dr[ir] = *p;
                ir += 1;
                tr = tr.union(p.b);
            }
            _ => {
                let (bl, br) = cut(ctx, p, split, &vl, &vr);
                dl[il] = Prim { b: bl, id: p.id };
                dr[ir] = Prim { b: br, id: p.id };
                il += 1;
                ir += 1;
                tl = tl.union(bl);
                tr = tr.union(br);
            }
        }
    }
    let (ml, mr) = metas(m, split, nl, nr, tl, tr);
    Ok(Some((ml, mr, nl)))
}
