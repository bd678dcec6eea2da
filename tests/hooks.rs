//! Visibility masks and intersection filters, in every path (single rays, packets, streams;
//! closest hit and occlusion; with and without the mailbox), checked against the kernel over
//! every triangle: masked meshes are not there, a filter's rejected hits are not there, a filter
//! that rejects everything sees every triangle a ray crosses (all hits along a ray), and a
//! filter is told the ray it was called for. Run under every `KDRAY_ISA` and with the wide BVH by
//! `tests/all.sh`.

mod common;
use common::brute::{KernelCandidate, brute_force_in, candidates_in, closest_key, key};
use common::*;
use kdray::{
    BuildOptions, Candidate, Filter, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene,
    TraceArgs, flags,
};
use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

const INTERSECTORS: [Intersector; 4] = [
    Intersector::TriaccelPluecker,
    Intersector::Watertight,
    Intersector::MollerTrumbore,
    Intersector::TriaccelProjection,
];

/// A room (tessellated axis-aligned walls, shared edges in the split planes) with a sphere and a
/// random soup in it: five meshes, rays crossing several of each.
fn meshes() -> Vec<Mesh> {
    let mut rng = Rng::new(5);
    vec![
        grid(8, 1, -1.0, 4.0),
        grid(8, 0, -2.0, 4.0),
        grid(8, 2, -2.0, 4.0),
        uv_sphere(12, [0.0, 0.0, 0.0], 0.8),
        soup(300, 3.0, &mut rng),
    ]
}

fn scene(intersector: Intersector) -> Scene {
    build_for(meshes(), intersector)
}

/// Camera rays over the room, and random rays from inside it (every direction, so packets of
/// mixed signs and streams of single rays are among them).
fn rays() -> Vec<Ray> {
    let mut rays = camera_rays([-2.0, -1.0, -2.0], [2.0, 3.0, 2.0], 24);
    rays.extend(random_rays([-1.5, -0.5, -1.5], [1.5, 2.5, 1.5], 256, 9));
    rays
}

/// What every path answers for `rays` under `args`: closest-hit keys and occlusion, from
/// single rays, packets (16 at a time) and one stream.
struct Answers {
    single: Vec<(u32, u32, u32, u32, u32)>,
    packet: Vec<(u32, u32, u32, u32, u32)>,
    stream: Vec<(u32, u32, u32, u32, u32)>,
    occluded1: Vec<bool>,
    occluded16: Vec<bool>,
    occluded_stream: Vec<bool>,
}

fn answers(scene: &Scene, rays: &[Ray], args: TraceArgs) -> Answers {
    let single = rays
        .iter()
        .map(|r| key(&scene.intersect1(r, args).unwrap()))
        .collect();
    let occluded1 = rays
        .iter()
        .map(|r| scene.occluded1(r, args).unwrap())
        .collect();
    let (mut packet, mut occluded16) = (Vec::new(), Vec::new());
    for chunk in rays.chunks(16) {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let mut h = HitPacket16::default();
        scene.intersect16(&valid, &p, &mut h, args).unwrap();
        let mut o = [false; 16];
        scene.occluded16(&valid, &p, &mut o, args).unwrap();
        packet.extend((0..chunk.len()).map(|i| key(&h.get(i))));
        occluded16.extend_from_slice(&o[..chunk.len()]);
    }
    let mut hits = vec![Hit::MISS; rays.len()];
    scene.intersect_stream(rays, &mut hits, args).unwrap();
    let mut occluded_stream = vec![false; rays.len()];
    scene
        .occluded_stream(rays, &mut occluded_stream, args)
        .unwrap();
    Answers {
        single,
        packet,
        stream: hits.iter().map(key).collect(),
        occluded1,
        occluded16,
        occluded_stream,
    }
}

/// Every path's answers equal the kernel's over all triangles with only the candidates `keep`
/// keeps.
fn check(
    what: &str,
    scene: &Scene,
    rays: &[Ray],
    cands: &[Vec<KernelCandidate>],
    args: TraceArgs,
    keep: &dyn Fn(&KernelCandidate) -> bool,
) {
    let a = answers(scene, rays, args);
    for (i, r) in rays.iter().enumerate() {
        let want = closest_key(&cands[i], keep);
        let blocked = cands[i].iter().any(keep);
        assert_eq!(a.single[i], want, "{what}: intersect1 {r:?}");
        assert_eq!(
            a.packet[i],
            want,
            "{what}: intersect16 lane {} {r:?}",
            i % 16
        );
        assert_eq!(a.stream[i], want, "{what}: stream ray {i} {r:?}");
        assert_eq!(a.occluded1[i], blocked, "{what}: occluded1 {r:?}");
        assert_eq!(a.occluded16[i], blocked, "{what}: occluded16 {r:?}");
        assert_eq!(
            a.occluded_stream[i], blocked,
            "{what}: occluded stream {r:?}"
        );
    }
}

struct Case {
    scene: Scene,
    rays: Vec<Ray>,
    cands: Vec<Vec<KernelCandidate>>,
}

fn case(intersector: Intersector) -> Case {
    let scene = scene(intersector);
    let rays = rays();
    let order = scene.tie_order().unwrap();
    let cands: Vec<_> = rays
        .iter()
        .map(|r| candidates_in(&scene, &order, r))
        .collect();
    // The reference is the brute force's closest hit when everything is kept.
    for (r, c) in rays.iter().zip(&cands) {
        assert_eq!(
            closest_key(c, |_| true),
            key(&brute_force_in(&scene, &order, r))
        );
    }
    Case { scene, rays, cands }
}

#[test]
fn masked_meshes_are_not_there_for_rays_without_their_bits() {
    for intersector in INTERSECTORS {
        let Case {
            mut scene,
            rays,
            cands,
        } = case(intersector);
        let masks = [0b001, 0b010, 0b100, 0b011, 0];
        for (g, &m) in masks.iter().enumerate() {
            scene.set_mesh_mask(g as u32, m).unwrap();
            assert_eq!(scene.mesh_mask(g as u32).unwrap(), m);
        }
        assert!(scene.is_built(), "a mask leaves the scene built");
        for ray_mask in [0b001, 0b010, 0b100, 0b110, !0, 0] {
            let keep = |c: &KernelCandidate| masks[c.geom_id as usize] & ray_mask != 0;
            let what = format!("{intersector:?}, ray mask {ray_mask:#b}");
            let args = TraceArgs::default().with_mask(ray_mask);
            check(&what, &scene, &rays, &cands, args, &keep);
        }
        // Back to every bit: the scene traces as if no mask had been set.
        for g in 0..masks.len() as u32 {
            scene.set_mesh_mask(g, !0).unwrap();
        }
        check("masks reset", &scene, &rays, &cands, 0.into(), &|_| true);
    }
}

/// A filter that keeps the candidates `keep` keeps, and records every call.
fn recording(
    keep: impl Fn(&Candidate) -> bool + Send + Sync + 'static,
) -> (Filter, Arc<Mutex<Vec<Candidate>>>) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    let f: Filter = Arc::new(move |c: &Candidate| {
        log.lock().unwrap().push(*c);
        keep(c)
    });
    (f, seen)
}

#[test]
fn filters_reject_what_they_reject_in_every_path() {
    for intersector in INTERSECTORS {
        let Case {
            mut scene,
            rays,
            cands,
        } = case(intersector);
        // An alpha-like cut-out on the sphere (by barycentrics) and every odd triangle of the
        // soup; the walls unfiltered. Pure functions of the candidate, so any order of calls
        // gives the same answer.
        let sphere = |u: f32, v: f32| u + 0.5 * v < 0.45;
        scene
            .set_mesh_filter(3, Some(Arc::new(move |c: &Candidate| sphere(c.u, c.v))))
            .unwrap();
        scene
            .set_mesh_filter(
                4,
                Some(Arc::new(|c: &Candidate| c.prim_id.is_multiple_of(2))),
            )
            .unwrap();
        assert!(scene.is_built(), "a filter leaves the scene built");
        let keep = |c: &KernelCandidate| match c.geom_id {
            3 => sphere(c.u, c.v),
            4 => c.prim_id.is_multiple_of(2),
            _ => true,
        };
        for flags in [flags::DEFAULT, flags::MAILBOX] {
            let what = format!("{intersector:?}, flags {flags}");
            check(&what, &scene, &rays, &cands, flags.into(), &keep);
        }
        // A mask hides a mesh before its filter is asked: the filter is never called.
        let (f, seen) = recording(|_| true);
        scene.set_mesh_filter(2, Some(f)).unwrap();
        scene.set_mesh_mask(2, 0b10).unwrap();
        let keep_masked = |c: &KernelCandidate| c.geom_id != 2 && keep(c);
        let args = TraceArgs::default().with_mask(0b01);
        check("mask and filter", &scene, &rays, &cands, args, &keep_masked);
        assert!(
            seen.lock().unwrap().is_empty(),
            "a hidden mesh's filter was called"
        );
        // Removed filters: back to the kernel's answers.
        for g in 2..5 {
            scene.set_mesh_filter(g, None).unwrap();
        }
        scene.set_mesh_mask(2, !0).unwrap();
        check("filters removed", &scene, &rays, &cands, 0.into(), &|_| {
            true
        });
    }
}

#[test]
fn a_filter_that_takes_everything_changes_nothing_and_sees_what_is_taken() {
    let Case {
        mut scene,
        rays,
        cands,
    } = case(Intersector::default());
    let want = answers(&scene, &rays, 0.into());
    let (f, seen) = recording(|_| true);
    for g in 0..5 {
        scene.set_mesh_filter(g, Some(f.clone())).unwrap();
    }
    check("accept all", &scene, &rays, &cands, 0.into(), &|_| true);
    // Bit for bit what the scene answers without a filter, and each candidate the kernel's.
    seen.lock().unwrap().clear();
    let got = answers(&scene, &rays, 0.into());
    assert_eq!(got.single, want.single);
    assert_eq!(got.packet, want.packet);
    let seen = seen.lock().unwrap();
    assert!(!seen.is_empty());
    for c in seen.iter() {
        assert!(
            c.ray_index < rays.len() as u64,
            "ray index {} of {} rays",
            c.ray_index,
            rays.len()
        );
    }
}

/// Every hit along every ray, through a filter that rejects each and records it, per path.
#[test]
fn all_hits_along_a_ray_through_a_filter_that_rejects_everything() {
    for intersector in INTERSECTORS {
        let Case {
            mut scene,
            rays,
            cands,
        } = case(intersector);
        let (f, seen) = recording(|_| false);
        for g in 0..5 {
            scene.set_mesh_filter(g, Some(f.clone())).unwrap();
        }
        // Every triangle the kernel reports on a ray, once per (ray, mesh, triangle).
        let want: BTreeSet<(u64, u32, u32)> = cands
            .iter()
            .enumerate()
            .flat_map(|(i, c)| c.iter().map(move |c| (i as u64, c.geom_id, c.prim_id)))
            .collect();
        let collect = |seen: &Mutex<Vec<Candidate>>| -> BTreeSet<(u64, u32, u32)> {
            let mut s = seen.lock().unwrap();
            let out = s
                .iter()
                .map(|c| (c.ray_index, c.geom_id, c.prim_id))
                .collect();
            s.clear();
            out
        };
        for flags in [flags::DEFAULT, flags::MAILBOX] {
            let what = format!("{intersector:?}, flags {flags}");
            // Single rays: the call numbers its one ray 0; the test numbers it by its index.
            let mut single = BTreeSet::new();
            for (i, r) in rays.iter().enumerate() {
                assert!(!scene.intersect1(r, flags).unwrap().is_hit(), "{what}");
                single.extend(collect(&seen).into_iter().map(|(_, g, p)| (i as u64, g, p)));
            }
            assert_eq!(single, want, "{what}: intersect1");
            let mut packets = BTreeSet::new();
            for (c, chunk) in rays.chunks(16).enumerate() {
                let (p, valid) = RayPacket16::from_rays(chunk);
                let mut h = HitPacket16::default();
                scene.intersect16(&valid, &p, &mut h, flags).unwrap();
                assert!((0..chunk.len()).all(|i| !h.get(i).is_hit()), "{what}");
                let base = 16 * c as u64;
                packets.extend(collect(&seen).into_iter().map(|(l, g, p)| (base + l, g, p)));
            }
            assert_eq!(packets, want, "{what}: intersect16");
            let mut hits = vec![Hit::MISS; rays.len()];
            scene.intersect_stream(&rays, &mut hits, flags).unwrap();
            assert!(hits.iter().all(|h| !h.is_hit()), "{what}");
            assert_eq!(collect(&seen), want, "{what}: stream");
            // Occlusion: nothing blocks, every candidate seen, each marked as occlusion.
            let mut o = vec![true; rays.len()];
            scene.occluded_stream(&rays, &mut o, flags).unwrap();
            assert!(o.iter().all(|&b| !b), "{what}");
            assert!(seen.lock().unwrap().iter().all(|c| c.occlusion == 1));
            assert_eq!(collect(&seen), want, "{what}: occluded stream");
        }
    }
}

/// The filter is told the ray it is called for: its origin and direction are those of the
/// call's ray `ray_index`, the point `org + t dir` lies on the triangle, and `occlusion` says
/// which query it is.
#[test]
fn a_filter_is_told_its_ray_and_query() {
    let mut scene = scene(Intersector::default());
    let rays = rays();
    let (f, seen) = recording(|_| false);
    for g in 0..5 {
        scene.set_mesh_filter(g, Some(f.clone())).unwrap();
    }
    let total = std::cell::Cell::new(0);
    let check_seen = |base: &[Ray], occlusion: u32, what: &str| {
        let mut s = seen.lock().unwrap();
        total.set(total.get() + s.len());
        for c in s.iter() {
            let r = &base[c.ray_index as usize];
            assert_eq!(
                (c.org, c.dir),
                (r.org, r.dir),
                "{what}: ray {}",
                c.ray_index
            );
            assert_eq!(c.occlusion, occlusion, "{what}");
            assert!(c.t >= r.tnear && c.t <= r.tfar, "{what}: t {}", c.t);
            let (u, v) = (c.u, c.v);
            assert!(
                u >= 0.0 && v >= 0.0 && u + v <= 1.0 + 1e-6,
                "{what}: u {u} v {v}"
            );
            let tri = scene.meshes()[c.geom_id as usize].triangle(c.prim_id as usize);
            let p = tri[0] * (1.0 - u - v) + tri[1] * u + tri[2] * v;
            let q = glam::Vec3::from(c.org) + c.t * glam::Vec3::from(c.dir);
            assert!((p - q).length() < 1e-3, "{what}: {p} is not {q}");
        }
        s.clear();
    };
    for r in &rays[..64] {
        scene.intersect1(r, 0).unwrap();
        check_seen(std::slice::from_ref(r), 0, "intersect1");
        scene.occluded1(r, 0).unwrap();
        check_seen(std::slice::from_ref(r), 1, "occluded1");
    }
    for chunk in rays.chunks(16) {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let mut h = HitPacket16::default();
        scene.intersect16(&valid, &p, &mut h, 0).unwrap();
        check_seen(chunk, 0, "intersect16");
        let mut o = [false; 16];
        scene.occluded16(&valid, &p, &mut o, 0).unwrap();
        check_seen(chunk, 1, "occluded16");
    }
    let mut hits = vec![Hit::MISS; rays.len()];
    scene.intersect_stream(&rays, &mut hits, 0).unwrap();
    check_seen(&rays, 0, "stream");
    assert!(total.get() > 1000, "{} candidates", total.get());
}

#[test]
fn unknown_meshes_are_errors_and_change_nothing() {
    let mut scene = scene(Intersector::default());
    let e = scene.set_mesh_mask(5, 1).unwrap_err();
    assert_eq!(e.kind(), kdray::ErrorKind::InvalidArgument);
    assert!(e.message().contains("geom_id 5"), "{}", e.message());
    assert!(
        scene
            .set_mesh_filter(99, Some(Arc::new(|_: &Candidate| true)))
            .is_err()
    );
    assert!(scene.mesh_mask(5).is_err());
    assert_eq!(scene.mesh_mask(4).unwrap(), !0);
    // Masks and filters stay with the scene across rebuilds and added meshes.
    scene.set_mesh_mask(1, 0b10).unwrap();
    scene.add_mesh(grid(2, 1, 5.0, 1.0)).unwrap();
    scene.build(&BuildOptions::default()).unwrap();
    assert_eq!(scene.mesh_mask(1).unwrap(), 0b10);
    assert_eq!(scene.mesh_mask(5).unwrap(), !0);
}
