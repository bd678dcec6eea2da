//! A renderer that sets the CPU's flush-to-zero and denormals-are-zero modes (MXCSR's FTZ and
//! DAZ, as Embree's documentation advises and the sample renderer and the Embree bench do)
//! gets the same scene and the same hits: the build's threads inherit the caller's modes.
//! Its own test binary, so that the build pools it makes are started under the modes.

mod common;

use common::closed::icosphere;
use common::{Rng, brute::key};
use kdray::{
    BuildOptions, BuildQuality, HitPacket16, INVALID_ID, Ray, RayPacket16, Scene, StructureSet,
};

/// MXCSR's FTZ (bit 15) and DAZ (bit 6).
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

/// Builds `scene` on a new thread with FTZ and DAZ set (if `flush`), with `threads` build
/// threads: a pool of that size not made before, so that its threads start under the modes.
#[allow(deprecated)]
fn build_on_thread(mut scene: Scene, options: BuildOptions, flush: bool) -> Scene {
    std::thread::spawn(move || {
        #[cfg(target_arch = "x86_64")]
        if flush {
            // SAFETY: sets this thread's floating-point modes, which only this test's build
            // (and the threads it starts) reads.
            unsafe {
                use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
                _mm_setcsr(_mm_getcsr() | FTZ_DAZ)
            };
        }
        scene.build(&options).unwrap();
        scene
    })
    .join()
    .unwrap()
}

#[test]
fn builds_under_flush_to_zero_give_the_same_scene() {
    // Large enough for the builds' parallel parts (the wide build splits in parallel from
    // 4,096 triangles, the kd build bins in chunks from 16,384).
    let sphere = icosphere(6, [0.3, -0.2, 0.1], 2.0);
    let scene = |flush: bool, threads: u32, quality: BuildQuality| {
        let mut s = Scene::new();
        s.add_mesh(sphere.mesh()).unwrap();
        let options = BuildOptions {
            structures: StructureSet::BOTH,
            quality,
            threads,
            ..Default::default()
        };
        build_on_thread(s, options, flush)
    };
    for (quality, plain_threads, flush_threads) in
        [(BuildQuality::High, 1, 2), (BuildQuality::Fast, 3, 4)]
    {
        let plain = scene(false, plain_threads, quality);
        let flushed = scene(true, flush_threads, quality);
        let (a, b) = (plain.info().unwrap(), flushed.info().unwrap());
        assert_eq!(
            (a.nodes, a.leaves, a.references, a.bytes_total),
            (b.nodes, b.leaves, b.references, b.bytes_total),
            "{quality:?}"
        );
        let mut rng = Rng::new(11);
        let mut hits = 0;
        for _ in 0..250 {
            let rays: Vec<Ray> = (0..16)
                .map(|_| {
                    let org = rng.unit_vector().map(|c| c * 5.0);
                    let to = rng.unit_vector().map(|c| c * 1.5);
                    Ray::new(org, [0, 1, 2].map(|a| to[a] - org[a]))
                })
                .collect();
            // Packets walk the kd-tree, single rays the wide BVH: both are checked.
            let (packet, valid) = RayPacket16::from_rays(&rays);
            let (mut p16, mut f16) = (HitPacket16::default(), HitPacket16::default());
            plain.intersect16(&valid, &packet, &mut p16, 0).unwrap();
            flushed.intersect16(&valid, &packet, &mut f16, 0).unwrap();
            for (k, ray) in rays.iter().enumerate() {
                let p = plain.intersect1(ray, 0).unwrap();
                let f = flushed.intersect1(ray, 0).unwrap();
                assert_eq!(key(&p), key(&f), "{quality:?} {ray:?}");
                assert_eq!(
                    key(&p16.get(k)),
                    key(&f16.get(k)),
                    "{quality:?} packet {ray:?}"
                );
                assert_eq!(key(&p16.get(k)), key(&f), "{quality:?} paths {ray:?}");
                hits += (f.geom_id != INVALID_ID) as u32;
            }
        }
        assert!(hits > 1000, "{hits}");
    }
}
