//! kd-tree build: structural invariants, determinism across thread counts, progress, options,
//! and hits against the double-precision reference on inputs that stress the build. Every test
//! runs for both builds (`high` and `fast` in each test's module).

mod common;
use common::*;
use glam::Vec3;
use kdray::kdtree::{self, KdBuildParams, KdTree, MAX_DEPTH_LIMIT, Progress};
use kdray::kernels::primitive::hit_box;
use kdray::reference::all_hits;
use kdray::{BuildOptions, BuildQuality, Mesh, Ray, Scene};

/// Walks the tree from the root; checks indices and figures; returns per-triangle reference
/// counts and the leaves as (depth, count).
fn check_tree(t: &KdTree, n: usize, max_depth: u32) -> (Vec<u32>, Vec<(u32, usize)>) {
    let mut seen = vec![0u32; n];
    let mut leaves = Vec::new();
    let mut visited = vec![false; t.nodes.len()];
    let mut stack = vec![(0usize, 0u32)];
    let mut refs = 0u64;
    while let Some((i, d)) = stack.pop() {
        assert!(i < t.nodes.len(), "node index {i} out of range");
        assert!(!visited[i], "node {i} reached twice");
        visited[i] = true;
        let nd = t.nodes[i];
        if nd.is_leaf() {
            assert!(d <= max_depth, "leaf at depth {d} > {max_depth}");
            if nd.count() >= 2 {
                assert!(
                    nd.first_ref() + nd.count() <= t.refs.len(),
                    "leaf refs out of range"
                );
            }
            for &p in nd.prims(&t.refs) {
                assert!((p as usize) < n, "triangle {p} out of range");
                seen[p as usize] += 1;
            }
            refs += nd.count() as u64;
            leaves.push((d, nd.count()));
        } else {
            assert!(nd.axis() < 3 && nd.split().is_finite());
            assert!(
                nd.first_child() + 1 < t.nodes.len(),
                "child index out of range"
            );
            stack.push((nd.first_child(), d + 1));
            stack.push((nd.first_child() + 1, d + 1));
        }
    }
    assert!(visited.iter().all(|&v| v), "unreachable nodes");
    assert_eq!(t.leaves, leaves.len() as u64);
    assert_eq!(t.references, refs);
    assert_eq!(t.max_depth, leaves.iter().map(|l| l.0).max().unwrap());
    assert!(t.max_depth <= MAX_DEPTH_LIMIT);
    assert!(t.sah_cost.is_finite() && t.sah_cost >= 0.0);
    if n > 0 {
        assert!(t.sah_cost > 0.0);
    }
    (seen, leaves)
}

/// The tree of build `q`.
fn build_q(q: BuildQuality, tris: &[[Vec3; 3]], p: &KdBuildParams, progress: &Progress) -> KdTree {
    match q {
        BuildQuality::High => kdtree::build(tris, p, progress).unwrap(),
        BuildQuality::Fast | BuildQuality::Refit => kdtree::build_fast(tris, p, progress).unwrap(),
    }
}

/// The default options with build `q`.
fn opts(q: BuildQuality) -> BuildOptions {
    BuildOptions {
        quality: q,
        ..Default::default()
    }
}

/// `$name::high` and `$name::fast`: the test body `$name(quality)` for each build.
macro_rules! both {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[test]
            fn high() {
                super::$name(kdray::BuildQuality::High)
            }
            #[test]
            fn fast() {
                super::$name(kdray::BuildQuality::Fast)
            }
        }
    )*};
}

fn build_in_pool(q: BuildQuality, tris: &[[Vec3; 3]], p: &KdBuildParams, threads: usize) -> KdTree {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| build_q(q, tris, p, &Progress::new()))
}

/// Checks a scene's hit against the reference (as tests/single_ray.rs does), counting in
/// `tally` what it excuses near edges.
fn check_ray(tally: &mut Tally, scene: &Scene, ray: &Ray) {
    tally.rays += 1;
    let hit = scene.intersect1(ray, 0).unwrap();
    let refs = all_hits(scene.meshes(), ray.org, ray.dir, ray.tnear, ray.tfar);
    let scale = ray
        .org
        .iter()
        .chain(ray.dir.iter())
        .fold(1e-30f64, |m, c| m.max(c.abs() as f64));
    // Looser in t than tests/single_ray.rs: the tree's job is the triangle; the kernel's t
    // accuracy (far origins, slivers) is tested there.
    let tol = |t: f64| 1e-4 * t.abs().max(1e-3 * scale) + 1e-6 * scale.min(1.0);
    match refs.first() {
        None => {
            if hit.is_hit() {
                // The f32 test may catch a ray the f64 reference lets through an edge or vertex.
                let at_edge = (hit.u.min(hit.v).min(1.0 - hit.u - hit.v) as f64) < EDGE;
                assert!(at_edge, "false hit {hit:?} for {ray:?}");
                tally.edge_false_hits += 1;
            }
        }
        Some(r0) => {
            if !hit.is_hit() {
                let near_edge = r0.u.min(r0.v).min(1.0 - r0.u - r0.v) < EDGE;
                assert!(near_edge, "missed {r0:?} for {ray:?}");
                tally.edge_misses += 1;
                return;
            }
            let ok = refs.iter().any(|r| {
                r.geom_id == hit.geom_id
                    && r.prim_id == hit.prim_id
                    && (r.t - r0.t).abs() <= tol(r0.t)
                    && (hit.t as f64 - r.t).abs() <= tol(r.t)
            });
            assert!(
                ok,
                "hit {hit:?} but reference {:?} for {ray:?}",
                &refs[..refs.len().min(3)]
            );
            assert!(scene.occluded1(ray, 0).unwrap());
            tally.hits += 1;
        }
    }
}

/// Rays per 1000 that [`check_ray`] may excuse (edge misses and edge false hits) in one
/// [`build_and_trace`]. Measured at 6f28c2b: none in any of the runs below (300 to 1500 rays
/// each); the ceiling leaves 1 of 500 rays, 3 of 1500.
const EXCUSED_PER_1000: f64 = 2.0;

/// Builds `meshes` with `opts`, checks the tree's invariants on the same input, then traces
/// `rays` random rays (origins in the box scaled by 2, some axis-parallel) against the reference.
fn build_and_trace(meshes: Vec<Mesh>, opts: &BuildOptions, rays: usize, seed: u64) {
    let tris = valid_triangles(&meshes);
    let t = build_q(opts.quality, &tris, &opts.kd, &Progress::new());
    let md = match opts.kd.max_depth {
        0 => KdBuildParams::default_max_depth(tris.len()),
        d => d,
    };
    let (seen, _) = check_tree(&t, tris.len(), md);
    assert!(seen.iter().all(|&c| c > 0), "a triangle is in no leaf");

    let mut scene = Scene::new();
    for m in meshes {
        scene.add_mesh(m).unwrap();
    }
    scene.build(opts).unwrap();
    let (lo, hi) = (t.bounds.min, t.bounds.max);
    let c = 0.5 * (lo + hi);
    let ext = (hi - lo).max_element();
    let mut rng = Rng::new(seed);
    let mut tally = Tally::default();
    for i in 0..rays {
        let o = c + Vec3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ) * ext;
        let mut dir = rng.unit_vector();
        if i % 5 == 0 {
            dir = [0.0; 3];
            dir[i % 3] = if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        // Some rays aimed at a triangle's centroid, so that many rays hit something.
        if i % 3 == 0 {
            let tri = tris[i % tris.len()];
            let target = (tri[0] + tri[1] + tri[2]) / 3.0;
            let d = target - o;
            if d.length() > 0.0 {
                dir = (d / d.length()).to_array();
            }
        }
        check_ray(&mut tally, &scene, &Ray::new(o.to_array(), dir));
    }
    tally.assert_excused_at_most(&format!("seed {seed}"), EXCUSED_PER_1000);
}

fn every_triangle_is_referenced_and_indices_are_in_range(q: BuildQuality) {
    let mut rng = Rng::new(11);
    let meshes = vec![
        soup(1500, 0.2, &mut rng),
        uv_sphere(16, [0.3, 0.0, 0.0], 0.7),
        grid(12, 1, 0.25, 1.5),
    ];
    let tris = valid_triangles(&meshes);
    let p = KdBuildParams::default();
    let t = build_q(q, &tris, &p, &Progress::new());
    let (seen, leaves) = check_tree(&t, tris.len(), KdBuildParams::default_max_depth(tris.len()));
    assert!(seen.iter().all(|&c| c > 0), "a triangle is in no leaf");
    assert!(t.references >= tris.len() as u64);
    // One-triangle leaves take no reference slot.
    let multi: usize = leaves.iter().filter(|l| l.1 >= 2).map(|l| l.1).sum();
    assert_eq!(t.refs.len(), multi);
    // The bounds are those of the triangles' hit boxes (each grown by the margin within which
    // the kernel may report a hit on it).
    let mut b = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for tri in &tris {
        let h = hit_box(tri);
        b = (b.0.min(h.min), b.1.max(h.max));
    }
    assert_eq!((t.bounds.min, t.bounds.max), b);
}

fn tree_is_identical_whatever_the_thread_count(q: BuildQuality) {
    let mut rng = Rng::new(12);
    let meshes = vec![
        soup(20000, 0.05, &mut rng),
        uv_sphere(40, [0.0, 0.0, 0.0], 0.8),
        grid(30, 2, 0.0, 2.0),
    ];
    let tris = valid_triangles(&meshes);
    let p = KdBuildParams::default();
    let a = build_in_pool(q, &tris, &p, 1);
    let b = build_in_pool(q, &tris, &p, 2);
    let c = build_in_pool(q, &tris, &p, 3);
    for o in [&b, &c] {
        assert_eq!(a.nodes, o.nodes);
        assert_eq!(a.refs, o.refs);
        assert_eq!(a.bounds, o.bounds);
        assert_eq!(a.sah_cost.to_bits(), o.sah_cost.to_bits());
        assert_eq!(
            (a.leaves, a.references, a.max_depth),
            (o.leaves, o.references, o.max_depth)
        );
    }
    // And from one run to the next.
    let d = build_in_pool(q, &tris, &p, 2);
    assert_eq!(b.nodes, d.nodes);
    assert_eq!(b.refs, d.refs);
}

fn progress_is_monotone_and_ends_at_one(q: BuildQuality) {
    let mut rng = Rng::new(13);
    let mut scene = Scene::new();
    scene.add_mesh(soup(30000, 0.05, &mut rng)).unwrap();
    let mut seen = Vec::new();
    scene
        .build_with_progress(&opts(q), &mut |f| seen.push(f))
        .unwrap();
    assert!(!seen.is_empty());
    assert!(
        seen.windows(2).all(|w| w[0] <= w[1]),
        "not monotone: {seen:?}"
    );
    assert!(seen.iter().all(|f| (0.0..=1.0).contains(f)));
    assert_eq!(*seen.last().unwrap(), 1.0);

    // The build's own figure ends at exactly 1 too.
    let tris = valid_triangles(scene.meshes());
    let p = Progress::new();
    build_q(q, &tris, &KdBuildParams::default(), &p);
    assert_eq!(p.get(), 1.0);
    let p = Progress::new();
    build_q(q, &[], &KdBuildParams::default(), &p);
    assert_eq!(p.get(), 1.0);
}

fn max_depth_is_honoured(q: BuildQuality) {
    let mut rng = Rng::new(14);
    let meshes = vec![soup(3000, 0.1, &mut rng)];
    let tris = valid_triangles(&meshes);
    for d in [1u32, 2, 5] {
        let p = KdBuildParams {
            max_depth: d,
            ..Default::default()
        };
        let t = build_q(q, &tris, &p, &Progress::new());
        let (seen, _) = check_tree(&t, tris.len(), d);
        assert!(seen.iter().all(|&c| c > 0));
        assert!(t.max_depth <= d);
        assert!(t.nodes.len() < 1 << (d + 1));
    }
    // A huge request is clamped to the traversal's stack limit.
    let p = KdBuildParams {
        max_depth: 1000,
        ..Default::default()
    };
    let t = build_q(q, &tris, &p, &Progress::new());
    assert!(t.max_depth <= MAX_DEPTH_LIMIT);
    // And a shallow tree still traces correctly.
    let opts = BuildOptions {
        kd: KdBuildParams {
            max_depth: 1,
            ..Default::default()
        },
        ..opts(q)
    };
    build_and_trace(meshes, &opts, 300, 140);
}

fn max_leaf_size_forces_splits_the_cost_model_would_not_make(q: BuildQuality) {
    let mut rng = Rng::new(15);
    let meshes = vec![soup(4000, 0.02, &mut rng)];
    let tris = valid_triangles(&meshes);
    // Intersection so cheap that the cost model alone keeps one leaf.
    let lazy = KdBuildParams {
        intersection_cost: 1e-4,
        max_depth: 64,
        ..Default::default()
    };
    let t = build_q(
        q,
        &tris,
        &KdBuildParams {
            max_leaf_size: u32::MAX >> 2,
            ..lazy
        },
        &Progress::new(),
    );
    assert_eq!(t.nodes.len(), 1);
    for m in [1u32, 8, 100] {
        let t = build_q(
            q,
            &tris,
            &KdBuildParams {
                max_leaf_size: m,
                ..lazy
            },
            &Progress::new(),
        );
        let (seen, leaves) = check_tree(&t, tris.len(), 64);
        assert!(seen.iter().all(|&c| c > 0));
        let over = leaves.iter().filter(|l| l.1 > m as usize).count();
        if m == 1 {
            // A few soup triangles overlap: no plane separates those.
            assert!(
                over * 100 < leaves.len(),
                "{over} of {} leaves over 1",
                leaves.len()
            );
        } else {
            // Small, mostly separated triangles: a count-reducing plane always exists.
            assert_eq!(over, 0, "leaves over {m}");
        }
    }
}

fn one_triangle_scene(q: BuildQuality) {
    let m = triangle_list(&[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]);
    let tris = valid_triangles(std::slice::from_ref(&m));
    let t = build_q(q, &tris, &KdBuildParams::default(), &Progress::new());
    check_tree(&t, 1, KdBuildParams::default_max_depth(1));
    build_and_trace(vec![m], &opts(q), 300, 16);
}

fn duplicate_triangles(q: BuildQuality) {
    let t = [[0.0, 0.0, 0.0], [1.0, 0.2, 0.1], [0.3, 1.0, -0.2]];
    let u = [[2.0, 0.0, 0.0], [3.0, 0.2, 0.1], [2.3, 1.0, -0.2]];
    let mut list = vec![t; 100];
    list.extend(vec![u; 40]);
    build_and_trace(vec![triangle_list(&list)], &opts(q), 400, 17);
}

fn everything_in_one_plane(q: BuildQuality) {
    // A flat root voxel: every triangle is planar on z.
    build_and_trace(vec![grid(40, 2, 0.5, 3.0)], &opts(q), 600, 18);
    build_and_trace(vec![grid(25, 0, -1.0, 1.0)], &opts(q), 300, 19);
}

fn triangles_in_split_planes_and_on_voxel_faces(q: BuildQuality) {
    // Axis-aligned grids on shared planes, crossing each other, plus a box whose faces are the
    // scene's bounds: planar events everywhere, many on the same positions.
    let mut meshes = Vec::new();
    for k in 0..3 {
        for off in [-1.0f32, 0.0, 0.5, 1.0] {
            meshes.push(grid(6, k, off, 2.0));
        }
    }
    meshes.push(uv_sphere(10, [0.0, 0.0, 0.0], 0.9));
    build_and_trace(meshes, &opts(q), 1500, 20);
}

fn huge_and_tiny_coordinates(q: BuildQuality) {
    let mut rng = Rng::new(21);
    let base = [
        uv_sphere(12, [0.2, -0.1, 0.0], 0.8),
        soup(300, 0.2, &mut rng),
    ];
    // As far as f32 triangles stay valid (their normal must not overflow or underflow).
    for s in [1e18f32, 1e-15] {
        let meshes: Vec<Mesh> = base.iter().map(|m| scaled(m, s)).collect();
        build_and_trace(meshes, &opts(q), 500, 22);
    }
    // Far from the origin: coordinates where f32 spacing is coarse.
    let mut rng = Rng::new(23);
    let far: Vec<[[f32; 3]; 3]> = (0..400)
        .map(|_| {
            let c = [1e5 + rng.range(0.0, 1000.0), rng.range(0.0, 1000.0), 5e4];
            [
                c,
                [c[0] + 10.0, c[1], c[2] + 3.0],
                [c[0], c[1] + 10.0, c[2] - 2.0],
            ]
        })
        .collect();
    build_and_trace(vec![triangle_list(&far)], &opts(q), 400, 24);
}

fn slivers_and_long_thin_triangles(q: BuildQuality) {
    let mut rng = Rng::new(25);
    let tris: Vec<[[f32; 3]; 3]> = (0..600)
        .map(|_| {
            let a = [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ];
            let b = [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ];
            let c = [a[0] + 1e-3 * rng.f32(), a[1] + 1e-3, a[2]];
            [a, b, c]
        })
        .collect();
    build_and_trace(vec![triangle_list(&tris)], &opts(q), 800, 26);
}

fn cost_constants_change_the_tree_but_not_the_hits(q: BuildQuality) {
    let mut rng = Rng::new(27);
    let meshes = vec![
        soup(2000, 0.1, &mut rng),
        uv_sphere(14, [0.0, 0.0, 0.0], 0.6),
    ];
    let mut sizes = Vec::new();
    for (ci, eb) in [(0.2f32, 0.0f32), (1.5, 0.2), (4.0, 0.8)] {
        let opts = BuildOptions {
            kd: KdBuildParams {
                intersection_cost: ci,
                empty_bonus: eb,
                ..Default::default()
            },
            ..opts(q)
        };
        let mut s = Scene::new();
        for m in &meshes {
            s.add_mesh(m.clone()).unwrap();
        }
        s.build(&opts).unwrap();
        sizes.push(s.info().unwrap().nodes);
        build_and_trace(meshes.clone(), &opts, 300, 28);
    }
    // Dearer intersections buy more nodes (up to the depth limit).
    assert!(sizes[0] < sizes[1] && sizes[0] < sizes[2], "{sizes:?}");
}

both!(
    every_triangle_is_referenced_and_indices_are_in_range,
    tree_is_identical_whatever_the_thread_count,
    progress_is_monotone_and_ends_at_one,
    max_depth_is_honoured,
    max_leaf_size_forces_splits_the_cost_model_would_not_make,
    one_triangle_scene,
    duplicate_triangles,
    everything_in_one_plane,
    triangles_in_split_planes_and_on_voxel_faces,
    huge_and_tiny_coordinates,
    slivers_and_long_thin_triangles,
    cost_constants_change_the_tree_but_not_the_hits,
);
