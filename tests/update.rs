//! `Scene::update_vertices` / `kdr_scene_update_vertices` (issue 16): a mesh's vertices replaced
//! in place, then a rebuild, trace exactly as a scene made afresh from the moved mesh does, with
//! both builds; a call that fails changes nothing. A refit (`BuildQuality::Refit`, issue 32)
//! traces as the brute force over the moved triangles on every path, and builds afresh where
//! there is nothing to refit.

mod common;
use common::brute::{brute_force_in, key};
use common::*;
use kdray::{
    BuildOptions, BuildQuality, ErrorKind, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16,
    Scene, StructureSet,
};

/// The sphere's vertices moved by a wave at time `t`.
fn wave(base: &Mesh, t: f32) -> Vec<[f32; 3]> {
    base.vertices()
        .unwrap()
        .iter()
        .map(|p| {
            let s = 1.0 + 0.2 * (4.0 * p[2] + t).sin();
            [p[0] * s, p[1] * s, p[2] + 0.1 * t]
        })
        .collect()
}

#[test]
fn updated_scene_traces_as_a_fresh_one() {
    let base = uv_sphere(20, [0.0; 3], 1.0);
    let floor = grid(8, 1, -1.5, 4.0);
    let mut rng = Rng::new(7);
    let rays: Vec<Ray> = (0..512)
        .map(|_| {
            let o = rng.unit_vector().map(|c| 3.0 * c);
            let target = rng.unit_vector().map(|c| 0.8 * c);
            Ray::new(o, [0, 1, 2].map(|a| target[a] - o[a]))
        })
        .collect();
    for quality in [BuildQuality::High, BuildQuality::Fast] {
        let opts = BuildOptions {
            quality,
            ..Default::default()
        };
        let mut scene = Scene::new();
        scene.add_mesh(floor.clone()).unwrap();
        let id = scene.add_mesh(base.clone()).unwrap();
        scene.build(&opts).unwrap();
        for frame in 0..4 {
            let v = wave(&base, frame as f32 * 0.7);
            scene.update_vertices(id, &v).unwrap();
            assert!(!scene.is_built());
            scene.build(&opts).unwrap();
            let mut fresh = Scene::new();
            fresh.add_mesh(floor.clone()).unwrap();
            fresh
                .add_mesh(Mesh::new(&v, base.triangles().unwrap()).unwrap())
                .unwrap();
            fresh.build(&opts).unwrap();
            assert_eq!(scene.info().unwrap().nodes, fresh.info().unwrap().nodes);
            assert_eq!(scene.tie_order().unwrap(), fresh.tie_order().unwrap());
            let mut hits = 0;
            for chunk in rays.chunks(16) {
                let (p, valid) = RayPacket16::from_rays(chunk);
                let (mut a, mut b) = (HitPacket16::default(), HitPacket16::default());
                scene.intersect16(&valid, &p, &mut a, 0).unwrap();
                fresh.intersect16(&valid, &p, &mut b, 0).unwrap();
                for (i, r) in chunk.iter().enumerate() {
                    let h = scene.intersect1(r, 0).unwrap();
                    assert_eq!(key(&h), key(&fresh.intersect1(r, 0).unwrap()), "{r:?}");
                    assert_eq!(key(&a.get(i)), key(&b.get(i)), "{r:?}");
                    assert_eq!(key(&a.get(i)), key(&h), "{r:?}");
                    hits += h.is_hit() as usize;
                }
            }
            assert!(
                hits > rays.len() / 2,
                "{quality:?} frame {frame}: {hits} hits"
            );
        }
    }
}

#[test]
fn a_failed_update_changes_nothing() {
    let mut scene = Scene::new();
    let m = uv_sphere(6, [0.0; 3], 1.0);
    let id = scene.add_mesh(m.clone()).unwrap();
    scene.build(&BuildOptions::default()).unwrap();
    let before = scene.meshes()[0].vertices().unwrap().to_vec();
    let moved: Vec<[f32; 3]> = before.iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect();
    let e = scene.update_vertices(id, &moved[1..]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert!(e.message().contains("vertex_count"), "{}", e.message());
    let e = scene.update_vertices(id + 1, &moved).unwrap_err();
    assert!(e.message().contains("geom_id"), "{}", e.message());
    let e = scene
        .update_vertices_strided(id, &moved.as_flattened()[..10], moved.len(), 3)
        .unwrap_err();
    assert!(e.message().contains("buffer"), "{}", e.message());
    // Still built, still the old vertices.
    assert!(scene.is_built());
    assert_eq!(scene.meshes()[0].vertices().unwrap(), &before[..]);
    // Strided input: every fourth float is padding.
    let padded: Vec<f32> = moved
        .iter()
        .flat_map(|p| [p[0], p[1], p[2], f32::NAN])
        .collect();
    scene
        .update_vertices_strided(id, &padded, moved.len(), 4)
        .unwrap();
    assert_eq!(scene.meshes()[0].vertices().unwrap(), &moved[..]);
}

/// Every path's hits on `scene` against the brute force over its triangles (in its tie order):
/// closest hits bit for bit, occlusion as the brute force's hit. Returns the hits.
fn assert_brute_force_on_every_path(scene: &Scene, rays: &[Ray], what: &str) -> usize {
    let order = scene.tie_order().unwrap();
    let want: Vec<Hit> = rays
        .iter()
        .map(|r| brute_force_in(scene, &order, r))
        .collect();
    for (i, r) in rays.iter().enumerate() {
        let h = scene.intersect1(r, 0).unwrap();
        assert_eq!(key(&h), key(&want[i]), "{what}: intersect1 of ray {i}");
        assert_eq!(
            scene.occluded1(r, 0).unwrap(),
            want[i].is_hit(),
            "{what}: occluded1 of ray {i}"
        );
    }
    for (c, chunk) in rays.chunks(16).enumerate() {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let mut h = HitPacket16::default();
        scene.intersect16(&valid, &p, &mut h, 0).unwrap();
        let mut o = [false; 16];
        scene.occluded16(&valid, &p, &mut o, 0).unwrap();
        for i in 0..chunk.len() {
            let w = &want[16 * c + i];
            assert_eq!(key(&h.get(i)), key(w), "{what}: intersect16 lane {i}");
            assert_eq!(o[i], w.is_hit(), "{what}: occluded16 lane {i}");
        }
    }
    let mut h = vec![Hit::MISS; rays.len()];
    scene.intersect_stream(rays, &mut h, 0).unwrap();
    let mut o = vec![false; rays.len()];
    scene.occluded_stream(rays, &mut o, 0).unwrap();
    for i in 0..rays.len() {
        assert_eq!(key(&h[i]), key(&want[i]), "{what}: stream ray {i}");
        assert_eq!(o[i], want[i].is_hit(), "{what}: occluded stream ray {i}");
    }
    want.iter().filter(|h| h.is_hit()).count()
}

/// The default build with both structures, whatever `KDRAY_STRUCTURES` says: the structures a
/// refit needs (the kd-tree alone has nothing to refit).
fn both() -> BuildOptions {
    BuildOptions {
        structures: StructureSet::BOTH,
        ..Default::default()
    }
}

/// A sphere large enough for the refit to split its subtrees over threads, a floor and a soup
/// of slivers through both.
fn animated() -> Vec<Mesh> {
    let mut rng = Rng::new(32);
    vec![
        uv_sphere(64, [0.0; 3], 1.0),
        grid(12, 1, -1.2, 4.0),
        soup(600, 0.6, &mut rng),
    ]
}

/// Frame `f` of `m`: every vertex moved by a wave of up to 5% of the scene's size, and more for
/// later frames (the refit's boxes then overlap more, the hits must stay exact).
fn frame(m: &Mesh, f: u32) -> Vec<[f32; 3]> {
    let a = 0.05 * f as f32;
    m.vertices()
        .unwrap()
        .iter()
        .map(|p| {
            [
                p[0] + a * (3.0 * p[1] + f as f32).sin(),
                p[1] + a * (2.0 * p[2]).cos(),
                p[2] - a * (5.0 * p[0]).sin(),
            ]
        })
        .collect()
}

fn rays_through(lo: f32, hi: f32) -> Vec<Ray> {
    let mut rays = random_rays([lo; 3], [hi; 3], 300, 5);
    rays.extend(camera_rays([lo; 3], [hi; 3], 14));
    rays
}

#[test]
fn refit_traces_as_the_brute_force_on_every_path() {
    let meshes = animated();
    let rays = rays_through(-1.6, 1.6);
    for intersector in Intersector::ALL {
        for structures in [StructureSet::BOTH, StructureSet::WIDE_BVH] {
            let what = format!("{intersector:?} {structures:?}");
            let opts = BuildOptions {
                intersector,
                structures,
                ..Default::default()
            };
            let refit = BuildOptions {
                quality: BuildQuality::Refit,
                ..opts
            };
            let mut scene = Scene::new();
            for m in &meshes {
                scene.add_mesh(m.clone()).unwrap();
            }
            scene.build(&opts).unwrap();
            let order = scene.tie_order().unwrap();
            let built = scene.info().unwrap();
            for f in 1..4 {
                for (g, m) in meshes.iter().enumerate() {
                    scene.update_vertices(g as u32, &frame(m, f)).unwrap();
                }
                scene.build(&refit).unwrap();
                let info = scene.info().unwrap();
                assert_eq!(info.quality, BuildQuality::Refit, "{what}");
                assert_eq!(info.structures, structures, "{what}");
                // The shape is kept: the same records in the same order.
                assert_eq!(scene.tie_order().unwrap(), order, "{what}");
                let hits = assert_brute_force_on_every_path(&scene, &rays, &what);
                assert!(hits > rays.len() / 3, "{what} frame {f}: {hits} hits");
            }
            // The figures of a refit scene: the sizes of its build, the counts of a fresh one.
            let mut fresh = Scene::new();
            for (g, m) in meshes.iter().enumerate() {
                fresh
                    .add_mesh(Mesh::new(&frame(m, 3), m.triangles().unwrap()).unwrap())
                    .unwrap();
                assert_eq!(fresh.meshes()[g].vertex_count(), m.vertex_count());
            }
            fresh.build(&opts).unwrap();
            let (a, b) = (scene.info().unwrap(), fresh.info().unwrap());
            assert_eq!(a.bytes_wide_bvh, built.bytes_wide_bvh, "{what}");
            assert_eq!(a.bytes_triangles, built.bytes_triangles, "{what}");
            assert_eq!(a.triangles, b.triangles, "{what}");
            assert_eq!(a.invalid_triangles, b.invalid_triangles, "{what}");
            assert_eq!(a.axis_aligned_triangles, b.axis_aligned_triangles, "{what}");
            // (The records' bytes are the build's: with the wide BVH its leaves start blocks of
            // records, and a fresh tree fills a different number of them up.)
            assert_eq!(
                a.bytes_total - a.bytes_nodes - a.bytes_references - a.bytes_triangles,
                b.bytes_total - b.bytes_nodes - b.bytes_references - b.bytes_triangles,
                "{what}"
            );
        }
    }
}

#[test]
fn a_refit_with_nothing_to_refit_builds_afresh() {
    let meshes = animated();
    let rays = rays_through(-1.6, 1.6);
    let refit = BuildOptions {
        quality: BuildQuality::Refit,
        ..both()
    };
    let quality = |s: &Scene| s.info().unwrap().quality;
    let mut scene = Scene::new();
    for m in &meshes {
        scene.add_mesh(m.clone()).unwrap();
    }
    // No build before.
    scene.build(&refit).unwrap();
    assert_eq!(quality(&scene), BuildQuality::Fast);
    // The vertices moved: a refit.
    scene.update_vertices(0, &frame(&meshes[0], 1)).unwrap();
    scene.build(&refit).unwrap();
    assert_eq!(quality(&scene), BuildQuality::Refit);
    // A rebuild without a move: nothing was kept to refit.
    scene.build(&refit).unwrap();
    assert_eq!(quality(&scene), BuildQuality::Fast);
    // A mesh added after the move.
    scene.update_vertices(0, &frame(&meshes[0], 2)).unwrap();
    scene.add_mesh(grid(3, 0, 1.5, 1.0)).unwrap();
    scene.build(&refit).unwrap();
    assert_eq!(quality(&scene), BuildQuality::Fast);
    assert_brute_force_on_every_path(&scene, &rays, "a mesh added");
    // Other structures than the build before's, and the kd-tree alone (nothing to refit).
    // (The build before had both; then the kd-tree alone, twice: it has no wide BVH to refit.)
    for structures in [
        StructureSet::WIDE_BVH,
        StructureSet::KD_TREE,
        StructureSet::KD_TREE,
    ] {
        scene.update_vertices(0, &frame(&meshes[0], 3)).unwrap();
        scene
            .build(&BuildOptions {
                structures,
                ..refit
            })
            .unwrap();
        assert_eq!(quality(&scene), BuildQuality::Fast, "{structures:?}");
        assert_brute_force_on_every_path(&scene, &rays, &format!("{structures:?}"));
    }
    // Another intersector.
    scene.build(&both()).unwrap();
    scene.update_vertices(0, &frame(&meshes[0], 1)).unwrap();
    scene
        .build(&BuildOptions {
            intersector: Intersector::Watertight,
            ..refit
        })
        .unwrap();
    assert_eq!(quality(&scene), BuildQuality::Fast);
    assert_brute_force_on_every_path(&scene, &rays, "another intersector");
}

#[test]
fn a_refit_builds_afresh_when_triangles_become_hittable_or_not() {
    let rays = rays_through(-1.6, 1.6);
    let refit = BuildOptions {
        quality: BuildQuality::Refit,
        ..both()
    };
    let sphere = uv_sphere(12, [0.0; 3], 1.0);
    let v = sphere.vertices().unwrap().to_vec();
    let tris = sphere.triangles().unwrap();
    // Triangle 5 collapsed to a point: invalid, never hit.
    let collapse = |v: &mut Vec<[f32; 3]>| {
        let [a, b, c] = tris[5];
        v[b as usize] = v[a as usize];
        v[c as usize] = v[a as usize];
    };
    let mut flat = v.clone();
    collapse(&mut flat);
    let invalid_of = |s: &Scene| s.info().unwrap().invalid_triangles;
    let mut scene = Scene::new();
    let id = scene.add_mesh(sphere.clone()).unwrap();
    scene.build(&both()).unwrap();
    assert_eq!(invalid_of(&scene), 0);
    // Triangles lose their area: a build afresh, which counts them invalid.
    scene.update_vertices(id, &flat).unwrap();
    scene.build(&refit).unwrap();
    assert_eq!(scene.info().unwrap().quality, BuildQuality::Fast);
    let collapsed = invalid_of(&scene);
    assert!(collapsed > 0);
    assert_brute_force_on_every_path(&scene, &rays, "collapsed");
    // Moved with the same triangles invalid: a refit.
    let moved: Vec<[f32; 3]> = flat.iter().map(|p| [p[0] + 0.01, p[1], p[2]]).collect();
    scene.update_vertices(id, &moved).unwrap();
    scene.build(&refit).unwrap();
    assert_eq!(scene.info().unwrap().quality, BuildQuality::Refit);
    assert_eq!(invalid_of(&scene), collapsed);
    assert_brute_force_on_every_path(&scene, &rays, "moved collapsed");
    // They get their area back: a build afresh, which can hit them.
    scene.update_vertices(id, &v).unwrap();
    scene.build(&refit).unwrap();
    assert_eq!(scene.info().unwrap().quality, BuildQuality::Fast);
    assert_eq!(invalid_of(&scene), 0);
    assert_brute_force_on_every_path(&scene, &rays, "restored");
}

#[test]
fn a_refit_of_an_instanced_scene_leaves_the_instancing_scene_as_it_was_until_rebuilt() {
    let rays = rays_through(-3.0, 3.0);
    let refit = BuildOptions {
        quality: BuildQuality::Refit,
        ..both()
    };
    let sphere = uv_sphere(24, [0.0; 3], 1.0);
    let mut child = Scene::new();
    let id = child.add_mesh(sphere.clone()).unwrap();
    child.build(&both()).unwrap();
    let mut parent = Scene::new();
    let moved = [1.0, 0.0, 0.0, 1.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    parent.add_instance(&child, &moved).unwrap();
    parent.build(&BuildOptions::default()).unwrap();
    let before: Vec<Hit> = rays
        .iter()
        .map(|r| parent.intersect1(r, 0).unwrap())
        .collect();
    // The parent holds the child's build: the refit works on a copy of it.
    child.update_vertices(id, &frame(&sphere, 2)).unwrap();
    child.build(&refit).unwrap();
    assert_eq!(child.info().unwrap().quality, BuildQuality::Refit);
    assert_brute_force_on_every_path(&child, &rays, "the refit child");
    assert!(parent.intersect1(&rays[0], 0).is_err(), "the child changed");
    parent.build(&BuildOptions::default()).unwrap();
    let mut changed = 0;
    for (r, b) in rays.iter().zip(&before) {
        let mut in_child = *r;
        in_child.org[0] -= 1.5;
        let want = child.intersect1(&in_child, 0).unwrap();
        let got = parent.intersect1(r, 0).unwrap();
        assert_eq!(
            (got.geom_id, got.prim_id),
            (want.geom_id, want.prim_id),
            "{r:?}"
        );
        changed += (key(&got) != key(b)) as usize;
    }
    assert!(changed > 0);
}
