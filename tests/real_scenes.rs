//! Single-ray hits on the real models against the brute-force double-precision reference, for
//! every intersector: coherent camera rays and random rays through the model's box. The misses
//! excused near edges are counted and bounded per model and intersector.

mod common;
use common::*;
use kdray::reference::all_hits;
use kdray::{BuildOptions, Intersector, Ray, Scene};

fn run(name: &str, ceilings: [f64; 4]) {
    let Some(path) = scene_file(name) else { return };
    let scenes = Intersector::ALL.map(|intersector| {
        let mut scene = Scene::new();
        scene.add_obj(&path).unwrap();
        scene
            .build(&BuildOptions {
                intersector,
                ..BuildOptions::default()
            })
            .unwrap();
        scene
    });
    let meshes = scenes[0].meshes();
    let (lo, hi) = bounds(&meshes[0]);
    let mut rays = camera_rays(lo, hi, 24);
    let mut rng = Rng::new(name.len() as u64);
    for _ in 0..300 {
        let p = [0, 1, 2].map(|a| rng.range(lo[a], hi[a]));
        rays.push(Ray::new(p, rng.unit_vector()));
    }
    let mut tallies = [Tally::default(); 4];
    for r in &rays {
        let refs = all_hits(meshes, r.org, r.dir, r.tnear, r.tfar);
        for (tally, scene) in tallies.iter_mut().zip(&scenes) {
            tally.check_against(scene, &refs, r);
        }
    }
    for ((k, tally), bound) in Intersector::ALL.iter().zip(&tallies).zip(ceilings) {
        tally.assert_excused_at_most(&format!("{name} {k:?}"), bound);
        assert!(
            tally.hits > rays.len() / 20,
            "{name} {k:?}: only {} of {} rays hit",
            tally.hits,
            rays.len()
        );
    }
}

/// Rays per 1000 whose miss may be excused near an edge (see `Tally`), in `Intersector::ALL`
/// order (TRIACCEL_PLUECKER, WATERTIGHT, MOLLER_TRUMBORE, TRIACCEL_PROJECTION). Measured at
/// 6f28c2b: none of the 876 rays for any model or intersector; the ceiling leaves 1.
const BUNNY_EXCUSED: [f64; 4] = [2.0; 4];
const TEAPOT_EXCUSED: [f64; 4] = [2.0; 4];
const SPONZA_COLUMN_EXCUSED: [f64; 4] = [2.0; 4];

#[test]
fn bunny_matches_reference() {
    run("bunny.obj", BUNNY_EXCUSED);
}

#[test]
fn teapot_matches_reference() {
    run("teapot.obj", TEAPOT_EXCUSED);
}

#[test]
fn sponza_column_matches_reference() {
    run("sponza_column.obj", SPONZA_COLUMN_EXCUSED);
}
