//! The wide BVH for single rays (`BuildOptions::structures`): its walk never loses a hit the
//! kernel reports. For every ray aimed at a vertex, an edge midpoint or a centroid of every
//! triangle (plus axis-parallel, grazing and random rays), `intersect1` returns exactly what
//! testing every triangle with the same kernel returns, and `occluded1` agrees; so do packets and
//! streams, which walk the kd-tree beside it, or the wide BVH lane by lane where the scene has it
//! alone: every path reports the same hits bit for bit with either.

mod common;
use common::brute::{brute_force, key};
use common::*;
use kdray::{
    BuildOptions, BuildQuality, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene,
    StructureSet,
};

fn build_wide(
    meshes: &[Mesh],
    intersector: Intersector,
    quality: BuildQuality,
    structures: StructureSet,
) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m.clone()).unwrap();
    }
    s.build(&BuildOptions {
        intersector,
        quality,
        structures,
        ..BuildOptions::default()
    })
    .unwrap();
    let info = s.info().unwrap();
    assert_eq!(info.structures, structures);
    assert_eq!(info.bytes_kd_tree > 0, structures.kd_tree);
    assert!(info.bytes_wide_bvh > 0);
    s
}

/// Rays from random points of `[lo, hi]` at every vertex, edge midpoint and centroid of the
/// meshes' triangles (up to `per_mesh` triangles each); every 7th straight along an axis, every
/// 11th grazing (its largest component shrunk to 1e-3 of the others).
fn aimed_rays(meshes: &[Mesh], per_mesh: usize, lo: f32, hi: f32, rng: &mut Rng) -> Vec<Ray> {
    let mut rays = Vec::new();
    for m in meshes {
        let step = (m.triangle_count() / per_mesh).max(1);
        for t in (0..m.triangle_count()).step_by(step) {
            let p = m.triangle(t);
            let targets = [
                p[0],
                (p[0] + p[1]) * 0.5,
                (p[1] + p[2]) * 0.5,
                (p[0] + p[1] + p[2]) / 3.0,
            ];
            for target in targets {
                let k = rays.len();
                let org = [0; 3].map(|_| rng.range(lo, hi));
                let mut d = [0, 1, 2].map(|a| target[a] - org[a]);
                if k % 7 == 0 {
                    let a = k % 3;
                    let mut o = target.to_array();
                    o[a] = hi + 1.0;
                    d = [0.0; 3];
                    d[a] = -1.0;
                    rays.push(Ray::new(o, d));
                    continue;
                }
                if k % 11 == 0 {
                    let a = (0..3)
                        .max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs()))
                        .unwrap();
                    let rest: f32 = (0..3).filter(|&i| i != a).map(|i| d[i].abs()).sum();
                    d[a] = 1e-3 * rest * d[a].signum();
                }
                rays.push(Ray::new(org, d));
            }
        }
    }
    for _ in 0..400 {
        rays.push(Ray::new(
            [0; 3].map(|_| rng.range(lo, hi)),
            rng.unit_vector(),
        ));
    }
    rays
}

/// Checks every ray (every path equal to the kernel over all triangles); returns the hits.
fn check(scene: &Scene, rays: &[Ray]) -> usize {
    let mut hits = 0;
    for chunk in rays.chunks(16) {
        let (packet, valid) = RayPacket16::from_rays(chunk);
        let mut ph = HitPacket16::default();
        scene.intersect16(&valid, &packet, &mut ph, 0).unwrap();
        let mut sh = vec![kdray::Hit::MISS; chunk.len()];
        scene.intersect_stream(chunk, &mut sh, 0).unwrap();
        for (i, r) in chunk.iter().enumerate() {
            let want = brute_force(scene, r);
            let single = scene.intersect1(r, 0).unwrap();
            assert_eq!(
                key(&single),
                key(&want),
                "single ray {r:?}: {single:?}, kernel over all triangles: {want:?}"
            );
            assert_eq!(scene.occluded1(r, 0).unwrap(), want.is_hit(), "{r:?}");
            assert_eq!(key(&ph.get(i)), key(&want), "packet lane {i} {r:?}");
            assert_eq!(key(&sh[i]), key(&want), "stream {r:?}");
            hits += want.is_hit() as usize;
        }
    }
    hits
}

fn check_all(name: &str, meshes: &[Mesh], rays: &[Ray]) {
    for structures in [StructureSet::BOTH, StructureSet::WIDE_BVH] {
        for quality in [BuildQuality::High, BuildQuality::Fast] {
            for k in Intersector::ALL {
                let scene = build_wide(meshes, k, quality, structures);
                let hits = check(&scene, rays);
                eprintln!(
                    "{name}, {k:?}, {quality:?}, {structures:?}: {hits} of {} rays hit",
                    rays.len()
                );
                assert!(hits > rays.len() / 4, "{name}: only {hits} hits");
            }
        }
    }
}

#[test]
fn shared_edges_and_vertices_of_a_room() {
    let meshes = vec![
        grid(12, 1, -1.0, 4.0),
        grid(12, 0, -2.0, 4.0),
        grid(12, 2, -2.0, 4.0),
        uv_sphere(16, [0.0, 0.0, 0.0], 0.8),
    ];
    let rays = aimed_rays(&meshes, 300, -1.5, 1.5, &mut Rng::new(41));
    check_all("room", &meshes, &rays);
}

#[test]
fn a_triangle_soup() {
    let mut rng = Rng::new(42);
    let meshes = vec![soup(2000, 0.25, &mut rng), grid(8, 2, 0.0, 2.0)];
    let rays = aimed_rays(&meshes, 300, -1.5, 1.5, &mut rng);
    check_all("soup", &meshes, &rays);
}

#[test]
fn far_from_the_origin() {
    let mut rng = Rng::new(43);
    let c = 1e4;
    let meshes = vec![
        uv_sphere(12, [c, c, c], 1.0),
        uv_sphere(8, [c + 1.5, c, c], 0.6),
        soup(300, 0.2, &mut rng),
    ];
    // The soup sits at the origin, seen from far away too.
    let rays = aimed_rays(&meshes[..2], 200, c - 2.0, c + 2.0, &mut rng);
    check_all("far", &meshes, &rays);
}

#[test]
fn bunny_vertices_and_edges() {
    let Some(path) = scene_file("bunny.obj") else {
        return;
    };
    let mut scene = Scene::new();
    scene.add_obj(&path).unwrap();
    let meshes = scene.meshes().to_vec();
    let (lo, hi) = bounds(&meshes[0]);
    let rays = aimed_rays(&meshes, 400, lo[0] - 0.05, hi[0] + 0.05, &mut Rng::new(44));
    for k in [Intersector::TriaccelPluecker, Intersector::Watertight] {
        let scene = build_wide(&meshes, k, BuildQuality::High, StructureSet::BOTH);
        let hits = check(&scene, &rays);
        eprintln!("bunny, {k:?}: {hits} of {} rays hit", rays.len());
    }
}

/// `KDRAY_STRUCTURES` sets the default of `BuildOptions::structures` (and so what C callers get
/// from `kdr_build_options_init`), read once per process: checked in child processes of this test.
#[test]
fn the_environment_chooses_the_structures_and_a_bad_value_fails_the_build() {
    if std::env::var_os("KDRAY_STRUCTURES_CHILD").is_some() {
        let mut s = Scene::new();
        s.add_mesh(grid(4, 2, 0.0, 1.0)).unwrap();
        match s.build(&BuildOptions::default()) {
            Ok(()) => println!("child: {:?}", s.info().unwrap().structures),
            Err(e) => println!("child: {:?} {}", e.kind(), e.message()),
        }
        return;
    }
    let both = format!("child: {:?}", StructureSet::BOTH);
    let kd = format!("child: {:?}", StructureSet::KD_TREE);
    let wide = format!("child: {:?}", StructureSet::WIDE_BVH);
    for (value, want) in [
        (None, both.as_str()),
        (Some(""), &both),
        (Some("both"), &both),
        (Some("kd"), &kd),
        (Some("WIDE"), &wide),
        (
            Some("yes"),
            "child: InvalidArgument KDRAY_STRUCTURES=yes is not one of both, kd, wide",
        ),
    ] {
        let mut child = std::process::Command::new(std::env::current_exe().unwrap());
        child
            .args([
                "--exact",
                "the_environment_chooses_the_structures_and_a_bad_value_fails_the_build",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("KDRAY_STRUCTURES_CHILD", "1");
        match value {
            Some(v) => child.env("KDRAY_STRUCTURES", v),
            None => child.env_remove("KDRAY_STRUCTURES"),
        };
        let out = child.output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            stdout.contains(want),
            "KDRAY_STRUCTURES={value:?}: {stdout}"
        );
    }
}
