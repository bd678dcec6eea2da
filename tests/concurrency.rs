//! A built scene is immutable and traced from many threads at once (the contract's Conventions):
//! several threads trace one scene with every entry point (single rays, 16-ray packets, streams)
//! while other threads build, trace and destroy scenes of their own, with other options. Every
//! result must be identical, bit for bit, to the single-threaded run: a renderer that splits an
//! image over threads must get the image it would get on one.

mod common;
use common::*;
use kdray::ffi::*;
use kdray::{BuildOptions, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene};
use std::ptr::null_mut;
use std::sync::Barrier;

const TRACERS: usize = 4;
const BUILDERS: usize = 2;
const ROUNDS: usize = 3;

/// A hit as raw bits, so `-0.0 != 0.0` and NaN payloads count as differences.
fn bits(h: &Hit) -> [u32; 8] {
    [
        h.t.to_bits(),
        h.u.to_bits(),
        h.v.to_bits(),
        h.ng[0].to_bits(),
        h.ng[1].to_bits(),
        h.ng[2].to_bits(),
        h.prim_id,
        h.geom_id,
    ]
}

fn meshes(seed: u64) -> Vec<Mesh> {
    let mut rng = Rng::new(seed);
    vec![
        uv_sphere(24, [0.0, 0.0, 0.0], 0.8),
        grid(16, 1, -0.9, 3.0),
        soup(1500, 0.15, &mut rng),
    ]
}

/// Camera rays over the scene, a few random ones from inside it, and some the contract says miss
/// (NaN, infinite, zero direction, empty interval): all of them must be deterministic too.
fn rays(seed: u64) -> Vec<Ray> {
    let mut rng = Rng::new(seed);
    let mut rays = camera_rays([-1.5; 3], [1.5; 3], 40);
    for _ in 0..256 {
        let o = [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ];
        rays.push(Ray::new(o, rng.unit_vector()));
    }
    let mut bad = Ray::new([0.0, 0.0, -3.0], [0.0, 0.0, 1.0]);
    bad.tnear = 2.0;
    bad.tfar = 1.0;
    rays.extend([
        bad,
        Ray::new([f32::NAN, 0.0, -3.0], [0.0, 0.0, 1.0]),
        Ray::new([0.0, 0.0, -3.0], [f32::INFINITY, 0.0, 1.0]),
        Ray::new([0.0, 0.0, -3.0], [0.0; 3]),
    ]);
    // Whole packets make the packet paths cover every ray.
    while !rays.len().is_multiple_of(16) {
        rays.push(Ray::new([0.1, 0.2, -3.0], [0.0, 0.0, 1.0]));
    }
    rays
}

fn scene(meshes: &[Mesh], options: &BuildOptions) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m.clone()).unwrap();
    }
    s.build(options).unwrap();
    s
}

/// What one full pass of every entry point produces.
#[derive(Debug, PartialEq)]
struct Results {
    single: Vec<[u32; 8]>,
    occluded: Vec<bool>,
    packets: Vec<[u32; 8]>,
    packets_occluded: Vec<bool>,
    stream: Vec<[u32; 8]>,
    stream_occluded: Vec<bool>,
}

/// Every 5th lane of each packet is inactive: its sentinel must come back untouched, so inactive
/// lanes are part of the compared results.
fn lane_valid(i: usize) -> bool {
    i % 5 != 3
}

fn sentinel_hit() -> Hit {
    Hit {
        t: -7.0,
        u: -7.0,
        v: -7.0,
        ng: [-7.0; 3],
        prim_id: 777,
        geom_id: 777,
        inst_id: 777,
    }
}

fn trace_all(s: &Scene, rays: &[Ray]) -> Results {
    let single = rays
        .iter()
        .map(|r| bits(&s.intersect1(r, 0).unwrap()))
        .collect();
    let occluded = rays.iter().map(|r| s.occluded1(r, 0).unwrap()).collect();
    let valid: [bool; 16] = std::array::from_fn(lane_valid);
    let mut packets = Vec::new();
    let mut packets_occluded = Vec::new();
    for chunk in rays.chunks_exact(16) {
        let mut p = RayPacket16::default();
        for (i, r) in chunk.iter().enumerate() {
            p.set(i, r);
        }
        let mut h = HitPacket16::default();
        for i in 0..16 {
            h.set(i, &sentinel_hit());
        }
        s.intersect16(&valid, &p, &mut h, 0).unwrap();
        packets.extend((0..16).map(|i| bits(&h.get(i))));
        let mut o = [true; 16];
        s.occluded16(&valid, &p, &mut o, 0).unwrap();
        packets_occluded.extend(o);
    }
    let mut stream = vec![Hit::MISS; rays.len()];
    s.intersect_stream(rays, &mut stream, 0).unwrap();
    let mut stream_occluded = vec![false; rays.len()];
    s.occluded_stream(rays, &mut stream_occluded, 0).unwrap();
    Results {
        single,
        occluded,
        packets,
        packets_occluded,
        stream: stream.iter().map(bits).collect(),
        stream_occluded,
    }
}

/// Options for the scenes the builder threads make: another build-thread count, the other
/// kernel path and another intersector than the shared scene's, so that scenes of different
/// configurations (and record types) are live at once.
fn builder_options(k: usize) -> BuildOptions {
    BuildOptions {
        threads: 1 + k as u32,
        axis_aligned_path: k % 2 == 1,
        intersector: Intersector::ALL[(k + 1) % Intersector::ALL.len()],
        ..BuildOptions::default()
    }
}

#[test]
fn tracing_one_scene_from_many_threads_while_others_build_is_bit_identical() {
    let shared_meshes = meshes(1);
    let shared_rays = rays(2);
    let shared = scene(&shared_meshes, &BuildOptions::default());
    let expected = trace_all(&shared, &shared_rays);
    // Sanity: the rays exercise hits and misses both, and the packet lanes agree with the single
    // path where active (the contract's "same hits" rule).
    assert!(expected.occluded.iter().filter(|&&o| o).count() > 100);
    assert!(expected.occluded.iter().filter(|&&o| !o).count() > 100);
    for (i, (p, s)) in expected.packets.iter().zip(&expected.single).enumerate() {
        if lane_valid(i % 16) {
            assert_eq!(p, s, "packet lane of ray {i}");
        } else {
            assert_eq!(
                *p,
                bits(&sentinel_hit()),
                "inactive lane of ray {i} written"
            );
        }
    }
    assert_eq!(expected.stream, expected.single);

    // Each builder thread's own scene and its single-threaded answers, computed up front.
    let own: Vec<(Vec<Mesh>, Vec<Ray>, Results)> = (0..BUILDERS)
        .map(|k| {
            let m = meshes(10 + k as u64);
            let r = rays(20 + k as u64);
            let res = trace_all(&scene(&m, &builder_options(k)), &r);
            (m, r, res)
        })
        .collect();

    let start = Barrier::new(TRACERS + BUILDERS);
    std::thread::scope(|sc| {
        for t in 0..TRACERS {
            let (shared, rays, expected, start) = (&shared, &shared_rays, &expected, &start);
            sc.spawn(move || {
                start.wait();
                for round in 0..ROUNDS {
                    let got = trace_all(shared, rays);
                    assert!(got == *expected, "tracer {t} round {round} differs");
                }
            });
        }
        for (k, (m, r, res)) in own.iter().enumerate() {
            let start = &start;
            sc.spawn(move || {
                start.wait();
                for round in 0..ROUNDS {
                    let s = scene(m, &builder_options(k));
                    let got = trace_all(&s, r);
                    assert!(got == *res, "builder {k} round {round} differs");
                    drop(s);
                }
            });
        }
    });
}

/// The same through the C ABI: one `KdrScene` traced from several threads (single, packet and
/// stream calls) while other threads create, fill, build, trace and destroy their own.
#[test]
fn the_c_abi_is_bit_identical_across_threads() {
    struct Owned(*mut KdrScene);
    impl Drop for Owned {
        fn drop(&mut self) {
            // SAFETY: created by kdr_scene_create, destroyed once.
            unsafe { kdr_scene_destroy(self.0) };
        }
    }
    fn c_scene(meshes: &[Mesh], options: &BuildOptions) -> Owned {
        let mut p = null_mut();
        // SAFETY: a valid out-pointer.
        assert_eq!(unsafe { kdr_scene_create(&mut p) }, KdrStatus::KDR_OK);
        let s = Owned(p);
        for m in meshes {
            let mut id = 0;
            let (v, i) = (
                m.vertices().unwrap().as_flattened(),
                m.triangles().unwrap().as_flattened(),
            );
            // SAFETY: live scene; `v` holds vertex_count packed xyz, `i` whole triangles.
            let st = unsafe {
                kdr_scene_add_triangles(
                    s.0,
                    v.as_ptr(),
                    m.vertex_count(),
                    12,
                    i.as_ptr(),
                    m.triangle_count(),
                    &mut id,
                )
            };
            assert_eq!(st, KdrStatus::KDR_OK);
        }
        let mut o = std::mem::MaybeUninit::<KdrBuildOptions>::uninit();
        // SAFETY: init fills every field.
        let mut o = unsafe {
            kdr_build_options_init(o.as_mut_ptr());
            o.assume_init()
        };
        o.threads = options.threads;
        o.axis_aligned_path = options.axis_aligned_path as u32;
        o.intersector = match options.intersector {
            Intersector::TriaccelPluecker => KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PLUECKER,
            Intersector::Watertight => KdrIntersector::KDR_INTERSECTOR_WATERTIGHT,
            Intersector::MollerTrumbore => KdrIntersector::KDR_INTERSECTOR_MOLLER_TRUMBORE,
            Intersector::TriaccelProjection => KdrIntersector::KDR_INTERSECTOR_TRIACCEL_PROJECTION,
        };
        // SAFETY: live scene, initialised options.
        assert_eq!(unsafe { kdr_scene_build(s.0, &o) }, KdrStatus::KDR_OK);
        s
    }
    fn c_trace_all(s: *const KdrScene, rays: &[Ray]) -> Results {
        let mut single = Vec::new();
        let mut occluded = Vec::new();
        for r in rays {
            let mut h = sentinel_hit();
            let mut o = 5;
            // SAFETY: live scene, valid ray and out-pointers.
            unsafe {
                assert_eq!(kdr_intersect1(s, r, &mut h, 0), KdrStatus::KDR_OK);
                assert_eq!(kdr_occluded1(s, r, &mut o, 0), KdrStatus::KDR_OK);
            }
            single.push(bits(&h));
            occluded.push(o != 0);
        }
        let valid: [i32; 16] = std::array::from_fn(|i| lane_valid(i) as i32);
        let mut packets = Vec::new();
        let mut packets_occluded = Vec::new();
        for chunk in rays.chunks_exact(16) {
            let mut p = RayPacket16::default();
            for (i, r) in chunk.iter().enumerate() {
                p.set(i, r);
            }
            let mut h = HitPacket16::default();
            for i in 0..16 {
                h.set(i, &sentinel_hit());
            }
            let mut o = [1i32; 16];
            // SAFETY: live scene, 16 lane flags, aligned packets.
            unsafe {
                assert_eq!(
                    kdr_intersect16(s, valid.as_ptr(), &p, &mut h, 0),
                    KdrStatus::KDR_OK
                );
                assert_eq!(
                    kdr_occluded16(s, valid.as_ptr(), &p, o.as_mut_ptr(), 0),
                    KdrStatus::KDR_OK
                );
            }
            packets.extend((0..16).map(|i| bits(&h.get(i))));
            packets_occluded.extend(o.map(|x| x != 0));
        }
        let mut stream = vec![sentinel_hit(); rays.len()];
        let mut stream_occluded = vec![5i32; rays.len()];
        // SAFETY: live scene; rays and outputs hold `rays.len()` elements each.
        unsafe {
            assert_eq!(
                kdr_intersect_stream(s, rays.as_ptr(), stream.as_mut_ptr(), rays.len(), 0),
                KdrStatus::KDR_OK
            );
            assert_eq!(
                kdr_occluded_stream(
                    s,
                    rays.as_ptr(),
                    stream_occluded.as_mut_ptr(),
                    rays.len(),
                    0
                ),
                KdrStatus::KDR_OK
            );
        }
        Results {
            single,
            occluded,
            packets,
            packets_occluded,
            stream: stream.iter().map(bits).collect(),
            stream_occluded: stream_occluded.iter().map(|&o| o != 0).collect(),
        }
    }

    let shared_meshes = meshes(3);
    let shared_rays = rays(4);
    let shared = c_scene(&shared_meshes, &BuildOptions::default());
    let expected = c_trace_all(shared.0, &shared_rays);
    // The C path gives what the safe API gives.
    assert!(
        expected
            == trace_all(
                &scene(&shared_meshes, &BuildOptions::default()),
                &shared_rays
            )
    );

    let own: Vec<(Vec<Mesh>, Vec<Ray>, Results)> = (0..BUILDERS)
        .map(|k| {
            let m = meshes(30 + k as u64);
            let r = rays(40 + k as u64);
            let res = c_trace_all(c_scene(&m, &builder_options(k)).0, &r);
            (m, r, res)
        })
        .collect();

    // The handle is Send + Sync (src/ffi asserts it); share it as a reference.
    // SAFETY: live until `shared` drops, after the scope.
    let handle: &KdrScene = unsafe { &*shared.0 };
    let start = Barrier::new(TRACERS + BUILDERS);
    std::thread::scope(|sc| {
        for t in 0..TRACERS {
            let (rays, expected, start) = (&shared_rays, &expected, &start);
            sc.spawn(move || {
                start.wait();
                for round in 0..ROUNDS {
                    assert!(
                        c_trace_all(handle, rays) == *expected,
                        "C tracer {t} round {round} differs"
                    );
                }
            });
        }
        for (k, (m, r, res)) in own.iter().enumerate() {
            let start = &start;
            sc.spawn(move || {
                start.wait();
                for round in 0..ROUNDS {
                    let s = c_scene(m, &builder_options(k));
                    assert!(
                        c_trace_all(s.0, r) == *res,
                        "C builder {k} round {round} differs"
                    );
                }
            });
        }
    });
}
