//! How a scene's meshes become what the traversals walk: the records of the valid triangles and
//! the structures over them, built from scratch, or refit after the vertices moved.

use crate::accel::{Ordered, Structures};
use crate::error::{Result, try_copy, try_vec};
use crate::geometry::{Aabb, Mesh};
use crate::kdtree::{self, Progress};
use crate::kernels::intersector::{records_for, with_records};
use crate::kernels::primitive::hit_box;
use crate::kernels::{Blocks, Primitive};
use crate::scene::{Accel, BuildOptions, BuildQuality, Prims, SceneInfo};
use crate::wide::{PADDING, WideBvh, is_padding};
use glam::Vec3;
use rayon::prelude::*;
use std::sync::Arc;

/// A build from scratch: the records of the meshes' valid triangles and the structures
/// `options` asks for ([`BuildQuality::Refit`] builds as [`BuildQuality::Fast`] here).
pub(crate) fn build_accel(
    meshes: Arc<Vec<Mesh>>,
    options: &BuildOptions,
    progress: &Progress,
) -> Result<Accel> {
    let options = &BuildOptions {
        quality: options.quality.afresh(),
        ..*options
    };
    let total: usize = meshes.iter().map(|m| m.triangle_count()).sum();
    let mut info = SceneInfo {
        triangles: total as u64,
        intersector: options.intersector,
        quality: options.quality,
        ..Default::default()
    };
    let (prims, structures): (Prims, _) = records_for!(options.intersector, P => {
        let (r, s) = records_and_structures::<P>(&meshes, total, options, progress, &mut info)?;
        (r.into(), s)
    });
    describe(&mut info, &prims, &structures, &meshes, options);
    Ok(Accel {
        prims,
        meshes,
        structures,
        options: *options,
        info,
        instances: None,
    })
}

/// The structures `options` asks for over triangles `corners` (`records` of them, tested
/// `leaf_block` at a time by single rays), in the record order they pick. The two are
/// independent builds over the same triangles.
fn build_structures(
    corners: &[[Vec3; 3]],
    records: usize,
    leaf_block: usize,
    options: &BuildOptions,
    progress: &Progress,
) -> Result<Ordered> {
    let want = options.structures;
    let (tree, wide) = rayon::join(
        || {
            want.kd_tree
                .then(|| match options.quality {
                    BuildQuality::High => kdtree::build(corners, &options.kd, progress),
                    BuildQuality::Fast | BuildQuality::Refit => {
                        kdtree::build_fast(corners, &options.kd, progress)
                    }
                })
                .transpose()
        },
        || {
            want.wide_bvh
                .then(|| WideBvh::build(corners, leaf_block))
                .transpose()
        },
    );
    let (tree, wide) = (tree?, wide?);
    if !want.kd_tree {
        // The kd build reports the progress; without it the build is done here.
        progress.report(1.0);
    }
    let bounds = corners
        .par_chunks(4096)
        .map(|c| c.iter().fold(Aabb::EMPTY, |a, t| a.union(hit_box(t))))
        .reduce(|| Aabb::EMPTY, Aabb::union);
    Structures::order(tree, wide, bounds, records)
}

/// The records of every valid triangle for test `P` and the structures over them, the records
/// in the order the structures index them. The records are made after the structures are built
/// (their validity decided before, by the same test), so that they are not held during the
/// build, and in that order, without a copy to reorder them.
fn records_and_structures<P: Primitive>(
    meshes: &[Mesh],
    total: usize,
    options: &BuildOptions,
    progress: &Progress,
    info: &mut SceneInfo,
) -> Result<(Blocks<P>, Structures)> {
    let valid = valid_triangles::<P>(meshes, total, info)?;
    let built = build_structures(
        &valid.corners,
        valid.corners.len(),
        P::LEAF_BLOCK,
        options,
        progress,
    )?;
    let ValidTriangles { corners, ids } = valid;
    let Ordered { structures, order } = built;
    let mut recs = Blocks::<P>::with_capacity(order.len(), "triangle records")?;
    // From the corners the builds read (one cache line each, where the mesh's are an index and
    // three vertices away). Not in parallel: rayon's queues would grow and keep memory that is
    // not the scene's, and the pass is a small part of a build. A slot of the order that fills a
    // leaf's last block holds the triangle before it without ids ([`is_padding`]), as filler
    // ([`Primitive::filler`]).
    let mut last = 0;
    for &k in &order {
        let (k, [g, i]) = match k {
            PADDING => (last, [PADDING, PADDING]),
            k => (k as usize, ids[k as usize]),
        };
        last = k;
        let rec = P::new(corners[k], i, g)
            .expect("the triangle was valid when the structures were built");
        recs.push(if g == PADDING { rec.filler() } else { rec });
    }
    Ok((recs, structures))
}

/// The triangles of a scene that test `P` can hit, in scene order (mesh, then triangle): their
/// corners, for the builds, and their ids (`[geom_id, prim_id]`), to make their records from.
struct ValidTriangles {
    corners: Vec<[Vec3; 3]>,
    ids: Vec<[u32; 2]>,
}

/// [`ValidTriangles`] of `meshes` (`total` triangles in all); counts invalid and axis-aligned
/// triangles into `info`. A shared mesh's indices are checked here, at each build.
fn valid_triangles<P: Primitive>(
    meshes: &[Mesh],
    total: usize,
    info: &mut SceneInfo,
) -> Result<ValidTriangles> {
    check_indices(meshes)?;
    let mut corners = try_vec::<[Vec3; 3]>(total, "triangle corners")?;
    let mut ids = try_vec::<[u32; 2]>(total, "triangle ids")?;
    for (g, mesh) in meshes.iter().enumerate() {
        for i in 0..mesh.triangle_count() {
            let p = mesh.triangle(i);
            match P::new(p, i as u32, g as u32) {
                Some(rec) => {
                    info.axis_aligned_triangles += rec.is_axis_aligned() as u64;
                    corners.push(p);
                    ids.push([g as u32, i as u32]);
                }
                None => info.invalid_triangles += 1,
            }
        }
    }
    Ok(ValidTriangles { corners, ids })
}

/// The figures of a built scene's holdings into `info` (its counts of triangles and the build's
/// quality set before).
fn describe(
    info: &mut SceneInfo,
    prims: &Prims,
    structures: &Structures,
    meshes: &[Mesh],
    options: &BuildOptions,
) {
    info.bytes_triangles = with_records!(prims, p => p.bytes()) as u64;
    if let Some(tree) = &structures.kd {
        info.nodes = tree.nodes.len() as u64;
        info.leaves = tree.leaves;
        info.references = tree.references;
        info.max_depth = tree.max_depth;
        info.sah_cost = tree.sah_cost;
        info.bytes_references = tree.bytes_references() as u64;
    }
    info.bytes_nodes = structures.bytes_nodes() as u64;
    info.structures = options.structures;
    info.bytes_kd_tree = structures.bytes_kd_tree() as u64;
    info.bytes_wide_bvh = structures.bytes_wide_bvh() as u64;
    let mesh_bytes: usize =
        meshes.iter().map(|m| m.bytes()).sum::<usize>() + std::mem::size_of_val(meshes);
    info.bytes_total = info.bytes_triangles
        + info.bytes_nodes
        + info.bytes_references
        + mesh_bytes as u64
        + std::mem::size_of::<Accel>() as u64;
}

/// A build after the vertices moved, from the build before (`previous`): refit
/// ([`BuildQuality::Refit`]) where that build has the shape to refit, else a build from
/// scratch. The build before is taken; if the refit fails (out of memory) it is left in
/// `previous`, still a shape to refit from.
pub(crate) fn refit_or_build(
    previous: &mut Option<Arc<Accel>>,
    meshes: Arc<Vec<Mesh>>,
    options: &BuildOptions,
    progress: &Progress,
) -> Result<Accel> {
    let refittable = |p: &Arc<Accel>| {
        p.options.intersector == options.intersector
            && p.options.structures == options.structures
            && p.structures.wide.is_some()
    };
    let Some(before) = previous.take().filter(refittable) else {
        return build_accel(meshes, options, progress);
    };
    let mut accel = match Arc::try_unwrap(before) {
        Ok(accel) => accel,
        Err(shared) => match copy_for_refit(&shared) {
            Ok(copy) => copy,
            Err(e) => {
                *previous = Some(shared);
                return Err(e);
            }
        },
    };
    match refit(&mut accel, &meshes, options, progress) {
        Ok(true) => Ok(Accel { meshes, ..accel }),
        Ok(false) => build_accel(meshes, options, progress),
        Err(e) => {
            *previous = Some(Arc::new(accel));
            Err(e)
        }
    }
}

/// A copy of what a refit changes of a build another scene holds too (it instances this one):
/// the records and the wide BVH (the kd-tree is built again).
fn copy_for_refit(shared: &Accel) -> Result<Accel> {
    let prims: Prims = with_records!(&shared.prims, p => p.try_clone()?.into());
    let wide = match &shared.structures.wide {
        Some(w) => Some(WideBvh {
            nodes: try_copy(&w.nodes, "wide BVH nodes")?,
            root: w.root,
        }),
        None => None,
    };
    Ok(Accel {
        prims,
        meshes: Arc::default(),
        structures: Structures {
            kd: None,
            wide,
            bounds: shared.structures.bounds,
        },
        options: shared.options,
        info: shared.info,
        instances: None,
    })
}

/// `accel` refit to the moved `meshes`: each record made again in its place, the wide BVH's
/// boxes from them, the kd-tree (if `options` asks for one) built again with
/// [`BuildQuality::Fast`]. `false` where the records would change: a triangle with a record
/// that can be hit no more, or one without that now can. On error (out of memory) `accel` may
/// be changed in part, keeping its shape.
fn refit(
    accel: &mut Accel,
    meshes: &[Mesh],
    options: &BuildOptions,
    progress: &Progress,
) -> Result<bool> {
    check_indices(meshes)?;
    let count = with_records!(&accel.prims, p => p.len());
    // The kd-tree's build reads the corners in record order; without it nothing per triangle
    // is allocated: the boxes read the moved triangles from the meshes.
    let want_kd = options.structures.kd_tree;
    let mut corners = Vec::new();
    if want_kd {
        corners = try_vec::<[Vec3; 3]>(count, "triangle corners")?;
        corners.resize(count, [Vec3::ZERO; 3]);
    }
    let moved = with_records!(&mut accel.prims, p => {
        remake_records(p, meshes, want_kd.then_some(&mut corners[..]))
    });
    let Some(axis_aligned) = moved else {
        return Ok(false);
    };
    let records = accel.info.triangles - accel.info.invalid_triangles;
    if accel.info.invalid_triangles != 0
        && records_for!(options.intersector, P => valid_count::<P>(meshes)) as u64 != records
    {
        return Ok(false);
    }
    let wide = accel
        .structures
        .wide
        .as_mut()
        .expect("refit needs a wide BVH");
    accel.structures.bounds = with_records!(&accel.prims, p => {
        let corners_of = |r: usize| match want_kd {
            true => corners[r],
            false => {
                let rec = p.get(r);
                meshes[rec.geom_id() as usize].triangle(rec.prim_id() as usize)
            }
        };
        wide.refit(&|records: std::ops::Range<usize>| {
            records.fold(Aabb::EMPTY, |a, r| a.union(hit_box(&corners_of(r))))
        })
    });
    accel.structures.kd = if want_kd {
        Some(with_records!(&accel.prims, p => kd_over_records(p, corners, options, progress))?)
    } else {
        None
    };
    progress.report(1.0);
    let mut info = SceneInfo {
        triangles: accel.info.triangles,
        invalid_triangles: accel.info.invalid_triangles,
        axis_aligned_triangles: axis_aligned,
        intersector: options.intersector,
        quality: BuildQuality::Refit,
        ..Default::default()
    };
    describe(&mut info, &accel.prims, &accel.structures, meshes, options);
    accel.info = info;
    accel.options = *options;
    Ok(true)
}

/// Each record of `recs` made again from its triangle in `meshes` (an [`is_padding`] record left as
/// it is), and, if asked, the triangle's corners into `corners` at the record's index; the count
/// of axis-aligned triangles. `None` if a triangle can be hit no more.
fn remake_records<P: Primitive>(
    recs: &mut Blocks<P>,
    meshes: &[Mesh],
    corners: Option<&mut [[Vec3; 3]]>,
) -> Option<u64> {
    match corners {
        Some(corners) => remake_into(recs, meshes, corners, |out, c| *out = c),
        None => remake_into(recs, meshes, &mut vec![(); recs.len()], |_, _| ()),
    }
}

/// [`remake_records`], each triangle's corners handed to `keep` with the record's `side` value.
fn remake_into<P: Primitive, T: Send>(
    recs: &mut Blocks<P>,
    meshes: &[Mesh],
    side: &mut [T],
    keep: impl Fn(&mut T, [Vec3; 3]) + Sync,
) -> Option<u64> {
    recs.par_update(4096, side, |_, rec, out| {
        if is_padding(rec) {
            return Some(0);
        }
        let (g, i) = (rec.geom_id(), rec.prim_id());
        let c = meshes[g as usize].triangle(i as usize);
        *rec = P::new(c, i, g)?;
        keep(out, c);
        Some(rec.is_axis_aligned() as u64)
    })
}

/// The kd-tree ([`BuildQuality::Fast`]) over the triangles of records `recs` (the [`is_padding`]
/// left out), their `corners` in record order; its references are the records' indices.
fn kd_over_records<P: Primitive>(
    recs: &Blocks<P>,
    mut corners: Vec<[Vec3; 3]>,
    options: &BuildOptions,
    progress: &Progress,
) -> Result<kdtree::KdTree> {
    let mut slots = try_vec::<u32>(recs.len(), "triangle order")?;
    // The padding's slots taken out in place: a triangle's corners move down to its rank.
    for r in 0..recs.len() {
        if !is_padding(&recs.get(r)) {
            corners[slots.len()] = corners[r];
            slots.push(r as u32);
        }
    }
    corners.truncate(slots.len());
    let mut kd = kdtree::build_fast(&corners, &options.kd, progress)?;
    kd.remap(&slots);
    Ok(kd)
}

/// How many triangles of `meshes` test `P` can hit.
fn valid_count<P: Primitive>(meshes: &[Mesh]) -> usize {
    meshes
        .iter()
        .map(|m| {
            (0..m.triangle_count())
                .filter(|&i| P::new(m.triangle(i), i as u32, 0).is_some())
                .count()
        })
        .sum()
}

/// The shared meshes' indices checked, at each build: the caller may have changed them.
fn check_indices(meshes: &[Mesh]) -> Result<()> {
    for (g, mesh) in meshes.iter().enumerate() {
        mesh.check_indices()
            .map_err(|e| e.context(&format!("mesh {g} (shared buffers)")))?;
    }
    Ok(())
}
