//! Single-ray hits on the real models against the brute-force double-precision reference:
//! coherent camera rays and random rays through the model's box.

mod common;
use common::*;
use kdray::{BuildOptions, Ray, Scene};

fn run(name: &str) {
    let Some(path) = scene_file(name) else { return };
    let mut scene = Scene::new();
    scene.add_obj(&path).unwrap();
    scene.build(&BuildOptions::default()).unwrap();
    let (lo, hi) = bounds(&scene.meshes()[0]);
    let mut rays = camera_rays(lo, hi, 24);
    let mut rng = Rng::new(name.len() as u64);
    for _ in 0..300 {
        let p = [0, 1, 2].map(|a| rng.range(lo[a], hi[a]));
        rays.push(Ray::new(p, rng.unit_vector()));
    }
    let mut hits = 0;
    for r in &rays {
        if check(&scene, scene.meshes(), r) && scene.intersect1(r, 0).unwrap().is_hit() {
            hits += 1;
        }
    }
    assert!(
        hits > rays.len() / 20,
        "{name}: only {hits} of {} rays hit",
        rays.len()
    );
}

#[test]
fn bunny_matches_reference() {
    run("bunny.obj");
}

#[test]
fn teapot_matches_reference() {
    run("teapot.obj");
}

#[test]
fn sponza_column_matches_reference() {
    run("sponza_column.obj");
}
