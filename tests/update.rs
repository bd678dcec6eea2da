//! `Scene::update_vertices` / `kdr_scene_update_vertices` (issue 16): a mesh's vertices replaced
//! in place, then a rebuild, trace exactly as a scene made afresh from the moved mesh does, with
//! both builds; a call that fails changes nothing.

mod common;
use common::brute::key;
use common::*;
use kdray::{BuildOptions, BuildQuality, ErrorKind, HitPacket16, Mesh, Ray, RayPacket16, Scene};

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
