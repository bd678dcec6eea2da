//! The four intersectors of `KdrIntersector`: each builds, reports hits with the same meaning
//! (t, barycentrics of v1 and v2, ng along cross(v1 - v0, v2 - v0), the user's ids) close to the
//! double-precision reference, stores what it says it stores, and WATERTIGHT lets no ray
//! through the seams of a closed mesh. (The accuracy lab's stability suite measures where each
//! one fails; this checks what a renderer switching between them relies on.)

mod common;
use common::*;
use kdray::reference;
use kdray::{BuildOptions, Intersector, Mesh, Ray, RayPacket16, Scene};

fn build(meshes: &[Mesh], intersector: Intersector) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m.clone()).unwrap();
    }
    s.build(&BuildOptions {
        intersector,
        ..BuildOptions::default()
    })
    .unwrap();
    s
}

#[test]
fn every_intersector_builds_and_says_what_it_stores() {
    let mut rng = Rng::new(1);
    // One zero-area triangle among them: invalid for every test.
    let meshes = [soup(200, 0.3, &mut rng), grid(2, 1, 0.0, 1.0)];
    let zero = Mesh::new(&[[0.0; 3], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]], &[[0, 1, 2]]).unwrap();
    let mut all = meshes.to_vec();
    all.push(zero);
    for k in Intersector::ALL {
        let bytes = k.record_bytes() as u64;
        // The sizes `SceneInfo::bytes_triangles` and the header document.
        assert!(
            bytes == 48 || bytes == 44,
            "{k:?}: {bytes} bytes, not documented"
        );
        let s = build(&all, k);
        let i = s.info().unwrap();
        assert_eq!(i.intersector, k);
        assert_eq!(i.triangles, 209);
        assert_eq!(i.invalid_triangles, 1, "{k:?}");
        assert_eq!(i.axis_aligned_triangles, 8, "{k:?}: the grid's");
        // 208 records; with the wide BVH, the default test's records lie in blocks of four,
        // each leaf starting one: a few records more.
        let records = 208 * bytes;
        if k.leaf_block() == 1 {
            assert_eq!(i.bytes_triangles, records, "{k:?}");
        } else {
            assert!(i.bytes_triangles >= records, "{k:?}");
            assert!(i.bytes_triangles <= records + records / 4, "{k:?}");
        }
        // Without the wide BVH, no block is filled up.
        let mut kd = Scene::new();
        for m in &all {
            kd.add_mesh(m.clone()).unwrap();
        }
        kd.build(&BuildOptions {
            intersector: k,
            structures: kdray::StructureSet::KD_TREE,
            ..BuildOptions::default()
        })
        .unwrap();
        assert_eq!(kd.info().unwrap().bytes_triangles, records, "{k:?}");
        assert!(i.bytes_total > i.bytes_triangles + i.bytes_nodes);
    }
}

/// The C enum `KdrIntersector` (written out for cbindgen) has exactly the table's intersectors,
/// with their values: the compile-time checks in `src/ffi/mod.rs` see only the table's rows.
#[test]
fn the_c_enum_lists_every_intersector_of_the_table() {
    let header = include_str!("../include/kdray.h");
    let in_header: Vec<(String, u32)> = header
        .lines()
        .filter_map(|l| l.trim().strip_prefix("KDR_INTERSECTOR_"))
        .filter_map(|l| {
            let (name, value) = l.trim_end_matches(',').split_once(" = ")?;
            Some((name.to_string(), value.parse().ok()?))
        })
        .collect();
    let in_table: Vec<(String, u32)> = Intersector::ALL
        .iter()
        .map(|&k| (k.name().to_string(), k as u32))
        .collect();
    assert_eq!(in_header, in_table);
}

/// Random rays at random points well inside random triangles: every method hits the aimed-at
/// triangle (or one in front), with t, u, v near the reference and ng pointing the same way.
#[test]
fn hits_mean_the_same_in_every_intersector() {
    let mut rng = Rng::new(2);
    let meshes = [soup(400, 0.4, &mut rng)];
    let tris = valid_triangles(&meshes);
    let scenes = Intersector::ALL.map(|k| build(&meshes, k));
    let mut compared = 0;
    for n in 0..2000 {
        let p = tris[n % tris.len()];
        let (b1, b2) = (rng.range(0.05, 0.9), rng.range(0.05, 0.9));
        let (b1, b2) = if b1 + b2 > 0.95 {
            (0.95 - b2, 0.95 - b1)
        } else {
            (b1, b2)
        };
        let target = p[0] + (p[1] - p[0]) * b1 + (p[2] - p[0]) * b2;
        let org = glam::Vec3::from(rng.unit_vector()) * 3.0;
        let ray = Ray::new(org.to_array(), (target - org).to_array());
        let Some(want) = reference::closest_hit(&meshes, ray.org, ray.dir, ray.tnear, ray.tfar)
        else {
            continue;
        };
        let q = meshes[0].triangle(want.prim_id as usize);
        let n_ref = (q[1] - q[0]).cross(q[2] - q[0]);
        // Only clear cases: the reference hit well inside its triangle, not grazing it (where
        // t and the hit point are ill-conditioned for any method).
        // Nor slivers, whose barycentrics are ill-conditioned.
        let cos = n_ref
            .normalize()
            .dot(glam::Vec3::from(ray.dir).normalize())
            .abs();
        let longest = [q[1] - q[0], q[2] - q[1], q[0] - q[2]].map(|e| e.length_squared());
        let shape = n_ref.length() / longest.iter().fold(0.0f32, |a, &b| a.max(b));
        if want.u < 1e-3
            || want.v < 1e-3
            || want.u + want.v > 1.0 - 1e-3
            || cos < 0.2
            || shape < 0.3
        {
            continue;
        }
        compared += 1;
        for (k, s) in Intersector::ALL.iter().zip(&scenes) {
            let h = s.intersect1(&ray, 0).unwrap();
            assert_eq!(h.prim_id, want.prim_id, "{k:?} {ray:?}");
            let rel = |a: f32, b: f64| ((a as f64 - b) / b.abs().max(1.0)).abs();
            assert!(rel(h.t, want.t) < 1e-5, "{k:?}: t {} vs {}", h.t, want.t);
            // Barycentrics through the point they give: a sliver's u may be off more than the
            // point is.
            let at = |u: f64, v: f64| {
                let d = |x: glam::Vec3| x.as_dvec3();
                d(q[0]) * (1.0 - u - v) + d(q[1]) * u + d(q[2]) * v
            };
            let off = (at(h.u as f64, h.v as f64) - at(want.u, want.v)).length();
            let size = (q[1] - q[0]).length().max((q[2] - q[0]).length()) as f64;
            assert!(
                off < 1e-5 * size,
                "{k:?}: off {off:e} size {size} tri {q:?} ray {ray:?} u, v = {}, {} vs {}, {}",
                h.u,
                h.v,
                want.u,
                want.v
            );
            assert!(
                glam::Vec3::from(h.ng).dot(n_ref) > 0.0,
                "{k:?}: ng {:?}",
                h.ng
            );
            assert!(s.occluded1(&ray, 0).unwrap());
        }
    }
    assert!(compared > 500, "{compared}");
}

/// Rays from the centre of a closed, welded sphere through every vertex and edge midpoint: a
/// miss is a leak. WATERTIGHT has none, in single rays, packets and streams; the others' leaks
/// are printed (the accuracy lab reports them).
#[test]
fn watertight_does_not_leak_at_vertices_and_edges() {
    for (c, r) in [
        ([0.0f32; 3], 1.0f32),
        ([1e4, -3e3, 2e4], 10.0),
        ([0.0; 3], 1e-3),
    ] {
        let m = uv_sphere(24, c, r);
        let mut rays = Vec::new();
        let v = m.vertices().unwrap();
        for t in m.triangles().unwrap() {
            for e in 0..3 {
                let (a, b) = (v[t[e] as usize], v[t[(e + 1) % 3] as usize]);
                for p in [a, [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]))] {
                    rays.push(Ray::new(c, [0, 1, 2].map(|i| p[i] - c[i])));
                }
            }
        }
        for k in Intersector::ALL {
            let s = build(std::slice::from_ref(&m), k);
            let single = rays
                .iter()
                .filter(|r| !s.intersect1(r, 0).unwrap().is_hit())
                .count();
            let mut packet = 0;
            for chunk in rays.chunks(16) {
                let (p, valid) = RayPacket16::from_rays(chunk);
                let mut occ = [false; 16];
                s.occluded16(&valid, &p, &mut occ, 0).unwrap();
                packet += (0..chunk.len()).filter(|&i| !occ[i]).count();
            }
            let mut hits = vec![kdray::Hit::MISS; rays.len()];
            s.intersect_stream(&rays, &mut hits, 0).unwrap();
            let stream = hits.iter().filter(|h| !h.is_hit()).count();
            eprintln!(
                "{k:?} at {c:?} radius {r}: leaks single {single}, packet {packet}, stream {stream} of {}",
                rays.len()
            );
            if k == Intersector::Watertight {
                assert_eq!((single, packet, stream), (0, 0, 0), "watertight leaked");
            }
        }
    }
}
