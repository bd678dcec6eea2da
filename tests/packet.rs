//! Packets and streams report exactly what single rays report, for the ISA in force
//! (`KDRAY_ISA`; CI runs this suite once per value): same triangle, bit-identical t, u, v.

mod common;
use common::*;
use kdray::kernels::dispatch::{CpuFeatures, Isa, choose};
use kdray::traverse::stats;
use kdray::{
    BuildOptions, ErrorKind, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene, flags,
};

fn build_with(meshes: Vec<Mesh>, axis_aligned_path: bool, intersector: Intersector) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m).unwrap();
    }
    let opts = BuildOptions {
        axis_aligned_path,
        intersector,
        ..BuildOptions::default()
    };
    s.build(&opts).unwrap();
    s
}

/// Every intersector: each has its own kernel in every path, and all must agree with themselves.
fn build(meshes: Vec<Mesh>, intersector: Intersector) -> Scene {
    build_with(meshes, true, intersector)
}

/// Same hit, to the bit: the kernel arithmetic per lane is the same in every path.
fn assert_same(what: &str, got: &Hit, want: &Hit, ray: &Ray) {
    let bits = |h: &Hit| {
        (
            h.geom_id,
            h.prim_id,
            h.is_hit().then(|| {
                (
                    h.t.to_bits(),
                    h.u.to_bits(),
                    h.v.to_bits(),
                    h.ng.map(f32::to_bits),
                )
            }),
        )
    };
    assert_eq!(
        bits(got),
        bits(want),
        "{what}: {got:?} but single ray {want:?} for {ray:?}"
    );
}

/// A hit record no trace call writes: shows that inactive lanes stay untouched.
const SENTINEL: Hit = Hit {
    t: -7.0,
    u: 3.0,
    v: 4.0,
    ng: [9.0; 3],
    prim_id: 12345,
    geom_id: 54321,
    inst_id: 54321,
};

/// Checks one packet (and its lanes as a stream) against single rays, mailbox on and off.
fn check_packet(scene: &Scene, rays: &[Ray; 16], valid: &[bool; 16]) {
    let mut packet = RayPacket16::default();
    for (i, r) in rays.iter().enumerate() {
        packet.set(i, r);
    }
    let single: Vec<Hit> = rays
        .iter()
        .map(|r| scene.intersect1(r, 0).unwrap())
        .collect();
    let single_occ: Vec<bool> = rays
        .iter()
        .map(|r| scene.occluded1(r, 0).unwrap())
        .collect();
    for f in [flags::DEFAULT, flags::MAILBOX, flags::NO_MAILBOX] {
        let mut hits = HitPacket16::default();
        for i in 0..16 {
            hits.set(i, &SENTINEL);
        }
        scene.intersect16(valid, &packet, &mut hits, f).unwrap();
        let mut occ = [false; 16];
        let sentinel_occ: [bool; 16] = std::array::from_fn(|i| i % 2 == 0);
        occ.copy_from_slice(&sentinel_occ);
        scene.occluded16(valid, &packet, &mut occ, f).unwrap();
        for i in 0..16 {
            if valid[i] {
                assert_same("intersect16", &hits.get(i), &single[i], &rays[i]);
                assert_eq!(
                    occ[i], single_occ[i],
                    "occluded16 lane {i} for {:?}",
                    rays[i]
                );
                assert_eq!(single_occ[i], single[i].is_hit(), "occluded1 vs intersect1");
            } else {
                assert_eq!(hits.get(i), SENTINEL, "inactive lane {i} written");
                assert_eq!(occ[i], sentinel_occ[i], "inactive lane {i} written");
            }
        }
    }
}

/// Checks a whole stream against single rays, mailbox on and off.
fn check_stream(scene: &Scene, rays: &[Ray]) {
    let single: Vec<Hit> = rays
        .iter()
        .map(|r| scene.intersect1(r, 0).unwrap())
        .collect();
    for f in [flags::DEFAULT, flags::MAILBOX, flags::NO_MAILBOX] {
        let mut hits = vec![SENTINEL; rays.len()];
        scene.intersect_stream(rays, &mut hits, f).unwrap();
        let mut occ = vec![false; rays.len()];
        scene.occluded_stream(rays, &mut occ, f).unwrap();
        for i in 0..rays.len() {
            assert_same("intersect_stream", &hits[i], &single[i], &rays[i]);
            assert_eq!(
                occ[i],
                single[i].is_hit(),
                "occluded_stream {i} for {:?}",
                rays[i]
            );
        }
    }
}

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / l)
}

/// A 4x4 tile of a pinhole camera at `eye` looking at `at` (a tile of `width` x `width` pixels
/// of a 90-degree view), the tile's corner at pixel (px, py).
fn camera_tile(eye: [f32; 3], at: [f32; 3], px: u32, py: u32, width: u32) -> [Ray; 16] {
    let f = normalize([at[0] - eye[0], at[1] - eye[1], at[2] - eye[2]]);
    let up = if f[1].abs() > 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let r = normalize([
        f[1] * up[2] - f[2] * up[1],
        f[2] * up[0] - f[0] * up[2],
        f[0] * up[1] - f[1] * up[0],
    ]);
    let u = [
        r[1] * f[2] - r[2] * f[1],
        r[2] * f[0] - r[0] * f[2],
        r[0] * f[1] - r[1] * f[0],
    ];
    std::array::from_fn(|i| {
        let x = 2.0 * ((px + (i as u32 % 4)) as f32 + 0.5) / width as f32 - 1.0;
        let y = 1.0 - 2.0 * ((py + (i as u32 / 4)) as f32 + 0.5) / width as f32;
        let d = [0, 1, 2].map(|k| f[k] + x * r[k] + y * u[k]);
        Ray::new(eye, d)
    })
}

/// Coherent camera tiles from a few eye points around `center` at distance `dist`, the whole
/// image of `width` x `width` pixels every `step` tiles; returns the tiles.
fn camera_tiles(center: [f32; 3], dist: f32, width: u32, step: u32) -> Vec<[Ray; 16]> {
    let eyes = [
        [center[0], center[1], center[2] + dist],
        [
            center[0] + dist * 0.6,
            center[1] + dist * 0.5,
            center[2] - dist * 0.6,
        ],
        [
            center[0] - dist * 0.7,
            center[1] - dist * 0.3,
            center[2] + dist * 0.6,
        ],
    ];
    let mut tiles = Vec::new();
    for eye in eyes {
        for ty in (0..width / 4).step_by(step as usize) {
            for tx in (0..width / 4).step_by(step as usize) {
                tiles.push(camera_tile(eye, center, tx * 4, ty * 4, width));
            }
        }
    }
    tiles
}

/// Shadow rays toward a point light from the hits of a tile (others invalid: tnear > tfar).
fn shadow_tile(scene: &Scene, tile: &[Ray; 16], light: [f32; 3]) -> ([Ray; 16], [bool; 16]) {
    let mut valid = [false; 16];
    let rays = std::array::from_fn(|i| {
        let h = scene.intersect1(&tile[i], 0).unwrap();
        if !h.is_hit() {
            return Ray {
                tnear: 1.0,
                tfar: 0.0,
                ..tile[i]
            };
        }
        valid[i] = true;
        let r = &tile[i];
        let p = [0, 1, 2].map(|k| r.org[k] + h.t * r.dir[k]);
        let d = [0, 1, 2].map(|k| light[k] - p[k]);
        Ray {
            org: p,
            tnear: 1e-4,
            dir: d,
            tfar: 1.0 - 1e-4,
        }
    });
    (rays, valid)
}

/// `n` packets of random rays, origins in the cube of half-side `extent` about the origin, each
/// packet's lanes in `groups` octants (1, 2 or 4) of `16 / groups` lanes each, in runs: at least
/// `DEFAULT_MIXED_MIN_LANES` (4) lanes per octant, so every lane that meets the scene's box
/// goes through the packet walk (in a mixed packet, as long as all of an octant's lanes do).
fn octant_packets(rng: &mut Rng, n: usize, extent: f32, groups: usize) -> Vec<[Ray; 16]> {
    assert!(matches!(groups, 1 | 2 | 4));
    (0..n)
        .map(|_| {
            // `groups` distinct octants.
            let mut octants = Vec::new();
            while octants.len() < groups {
                let o = (rng.next_u64() >> 40) as usize % 8;
                if !octants.contains(&o) {
                    octants.push(o);
                }
            }
            std::array::from_fn(|i| {
                let o = octants[i / (16 / groups)];
                let org = [0; 3].map(|_| rng.range(-extent, extent));
                let d = rng.unit_vector();
                let dir = std::array::from_fn(|a| {
                    let sign = if o >> a & 1 != 0 { -1.0 } else { 1.0 };
                    sign * d[a].abs()
                });
                Ray::new(org, dir)
            })
        })
        .collect()
}

/// `n` bundles of 16 rays for streams: random origins in the cube of half-side `extent`,
/// directions in one octant within the cone a stream run accepts (cosine at least
/// `stream::MIN_COS` = 0.8 to the bundle's first ray).
fn bundles(rng: &mut Rng, n: usize, extent: f32) -> Vec<[Ray; 16]> {
    let octant = |d: &[f32; 3]| d.map(|c| c.is_sign_negative());
    (0..n)
        .map(|_| {
            let lead = rng.unit_vector();
            std::array::from_fn(|i| {
                let org = [0; 3].map(|_| rng.range(-extent, extent));
                if i == 0 {
                    return Ray::new(org, lead);
                }
                loop {
                    let w = rng.unit_vector();
                    let d = normalize([0, 1, 2].map(|a| lead[a] + 0.5 * w[a]));
                    let cos = (0..3).map(|a| d[a] * lead[a]).sum::<f32>();
                    if octant(&d) == octant(&lead) && cos >= 0.85 {
                        return Ray::new(org, d);
                    }
                }
            })
        })
        .collect()
}

/// What the stats counters (feature `stats`) say the packet and stream calls traced: lanes
/// that met the scene's box (counted by single rays, which walk only those), and how many of
/// them the calls traced as single rays instead of in a packet walk.
#[derive(Default)]
struct Walked {
    streams: usize,
    packet_lanes: u64,
    packet_single: u64,
    stream_rays: u64,
    stream_single: u64,
}

impl Walked {
    /// Counts one `intersect16` of `rays` (every lane valid).
    fn packet(&mut self, scene: &Scene, rays: &[Ray; 16]) {
        if !stats::ENABLED {
            return;
        }
        stats::take();
        for r in rays {
            scene.intersect1(r, 0).unwrap();
        }
        self.packet_lanes += stats::take().single_rays;
        let mut packet = RayPacket16::default();
        for (i, r) in rays.iter().enumerate() {
            packet.set(i, r);
        }
        let mut hits = HitPacket16::default();
        scene
            .intersect16(&[true; 16], &packet, &mut hits, flags::DEFAULT)
            .unwrap();
        let s = stats::take();
        assert_eq!(s.packet_rays_single, s.single_rays, "{s:?}");
        self.packet_single += s.single_rays;
    }

    /// Counts one `intersect_stream` of `rays`.
    fn stream(&mut self, scene: &Scene, rays: &[Ray]) {
        if !stats::ENABLED {
            return;
        }
        self.streams += 1;
        stats::take();
        for r in rays {
            scene.intersect1(r, 0).unwrap();
        }
        self.stream_rays += stats::take().single_rays;
        let mut hits = vec![Hit::default(); rays.len()];
        scene
            .intersect_stream(rays, &mut hits, flags::DEFAULT)
            .unwrap();
        self.stream_single += stats::take().single_rays;
    }

    /// Every lane and stream ray that met the box went through a packet walk. Without the
    /// feature there is nothing to assert: `.ci/run` runs this suite with `--features stats`
    /// and `KDRAY_REQUIRE_STATS=1`, which fails here if the counters are missing.
    fn assert_all(&self, what: &str) {
        if !stats::ENABLED {
            assert!(
                std::env::var_os("KDRAY_REQUIRE_STATS").is_none_or(|v| v != "1"),
                "KDRAY_REQUIRE_STATS=1 but the stats counters are compiled out (--features stats)"
            );
            eprintln!("{what}: lanes traced by packet walks not counted (feature `stats` off)");
            return;
        }
        println!(
            "{what}: the packet walk traced {} of the {} packet lanes that met the scene box",
            self.packet_lanes - self.packet_single,
            self.packet_lanes
        );
        if self.streams > 0 {
            println!(
                "{what}: and {} of the {} stream rays",
                self.stream_rays - self.stream_single,
                self.stream_rays
            );
        }
        assert!(self.packet_lanes > 0, "{what}: no packet lane met the box");
        assert!(
            self.streams == 0 || self.stream_rays > 0,
            "{what}: no stream ray met the box"
        );
        assert_eq!(
            self.packet_single, 0,
            "{what}: {} of {} packet lanes traced as single rays",
            self.packet_single, self.packet_lanes
        );
        assert_eq!(
            self.stream_single, 0,
            "{what}: {} of {} stream rays traced as single rays",
            self.stream_single, self.stream_rays
        );
    }
}

/// Lanes that must miss whatever the scene: NaN, infinities, zero direction, tnear > tfar.
fn poison(i: usize, r: Ray) -> Ray {
    match i % 6 {
        0 => Ray {
            org: [f32::NAN, r.org[1], r.org[2]],
            ..r
        },
        1 => Ray {
            dir: [r.dir[0], f32::INFINITY, r.dir[2]],
            ..r
        },
        2 => Ray { dir: [0.0; 3], ..r },
        3 => Ray {
            tnear: 2.0,
            tfar: 1.0,
            ..r
        },
        4 => Ray {
            tfar: f32::NAN,
            ..r
        },
        _ => Ray {
            org: [r.org[0], f32::NEG_INFINITY, r.org[2]],
            ..r
        },
    }
}

/// Runs the packet and stream checks over `tiles`: as given, with every third lane inactive,
/// with poisoned lanes, with random lanes mixed in (mixed signs), and as one stream.
fn check_tiles(scene: &Scene, tiles: &[[Ray; 16]], rng: &mut Rng) {
    let all = [true; 16];
    let mut stream = Vec::new();
    for (k, tile) in tiles.iter().enumerate() {
        check_packet(scene, tile, &all);
        stream.extend_from_slice(tile);
        match k % 4 {
            0 => {
                let valid: [bool; 16] = std::array::from_fn(|i| (i + k) % 3 != 0);
                check_packet(scene, tile, &valid);
            }
            1 => {
                let mut t = *tile;
                for i in (k % 5..16).step_by(5) {
                    t[i] = poison(i + k, t[i]);
                }
                check_packet(scene, &t, &all);
                stream.extend_from_slice(&t);
            }
            2 => {
                let mut t = *tile;
                for i in (k % 3..16).step_by(3) {
                    t[i].dir = rng.unit_vector();
                }
                check_packet(scene, &t, &all);
            }
            _ => {
                // Mirror some lanes: same line, opposite sign on one axis.
                let mut t = *tile;
                for i in (0..16).step_by(2) {
                    t[i].dir[k % 3] = -t[i].dir[k % 3];
                }
                check_packet(scene, &t, &all);
            }
        }
    }
    check_stream(scene, &stream);
}

fn procedural() -> Vec<Mesh> {
    vec![
        uv_sphere(24, [0.0, 0.0, 0.0], 1.0),
        grid(16, 0, -2.0, 5.0),
        grid(16, 1, 2.0, 5.0),
        grid(16, 2, -2.0, 5.0),
    ]
}

#[test]
fn isa_in_force_is_named() {
    let name = kdray::kernels::isa_name();
    assert!(
        ["avx512", "avx2", "sse4.1", "scalar"].contains(&name),
        "{name}"
    );
    if let Ok(v) = std::env::var("KDRAY_ISA") {
        let want = match v.as_str() {
            "sse" => "sse4.1",
            other => other,
        };
        if !v.is_empty() {
            assert_eq!(name, want);
        }
    }
}

#[test]
fn unknown_or_unavailable_isa_is_refused() {
    let err = choose(Some("avx512"), CpuFeatures::NONE).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
    assert!(err.message().contains("KDRAY_ISA=avx512") && err.message().contains("AVX-512F"));
    let cpu = CpuFeatures {
        sse41: true,
        avx2: false,
        avx512f: false,
    };
    assert_eq!(
        choose(Some("avx2"), cpu).unwrap_err().kind(),
        ErrorKind::InvalidArgument
    );
    assert_eq!(choose(Some("sse"), cpu).unwrap(), Isa::Sse41);
    let err = choose(Some("neon"), CpuFeatures::detect()).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
    assert!(err.message().contains("neon"), "{}", err.message());
    assert_eq!(
        choose(Some("scalar"), CpuFeatures::NONE).unwrap(),
        Isa::Scalar
    );
    assert_eq!(choose(None, CpuFeatures::NONE).unwrap(), Isa::Scalar);
    let all = CpuFeatures {
        sse41: true,
        avx2: true,
        avx512f: true,
    };
    assert_eq!(choose(None, all).unwrap(), Isa::Avx512);
}

/// The refusal reaches `Scene::build` (checked in a child process: the choice is cached per
/// process, so it must not be made in this one).
#[test]
fn build_refuses_a_bad_kdray_isa() {
    if std::env::var_os("KDRAY_PACKET_TEST_CHILD").is_some() {
        let mut s = Scene::new();
        s.add_mesh(grid(2, 2, 0.0, 1.0)).unwrap();
        let err = s.build(&BuildOptions::default()).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::InvalidArgument);
        assert!(
            err.message().contains("KDRAY_ISA=bogus"),
            "{}",
            err.message()
        );
        return;
    }
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "build_refuses_a_bad_kdray_isa",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("KDRAY_ISA", "bogus")
        .env("KDRAY_PACKET_TEST_CHILD", "1")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("1 passed"),
        "child: {text}"
    );
}

#[test]
fn procedural_coherent_and_mixed_packets_match_single_rays() {
    for k in Intersector::ALL {
        let mut rng = Rng::new(11);
        let scene = build(procedural(), k);
        let tiles = camera_tiles([0.0, 0.0, 0.0], 4.5, 64, 3);
        check_tiles(&scene, &tiles, &mut rng);
        // Shadow rays toward a light, as a renderer casts them.
        for tile in tiles.iter().step_by(2) {
            let (rays, valid) = shadow_tile(&scene, tile, [1.5, 1.7, 1.2]);
            check_packet(&scene, &rays, &valid);
        }
    }
}

#[test]
fn random_rays_match_single_rays() {
    let mut walked = Walked::default();
    for k in Intersector::ALL {
        let mut rng = Rng::new(12);
        let scene = build(vec![soup(3000, 0.3, &mut rng), soup(500, 0.1, &mut rng)], k);
        // Random rays packed by octant: lanes of a mixed-sign packet whose octant holds fewer
        // than 4 of them would go through single::trace, the code they are compared with.
        // Whole packets in one octant, origins also outside the box; packets of 2 and 4 octants
        // (8 and 4 lanes each), origins inside the box so that every lane is active.
        let mut packets = octant_packets(&mut rng, 40, 2.0, 1);
        packets.extend(octant_packets(&mut rng, 40, 1.0, 2));
        packets.extend(octant_packets(&mut rng, 40, 1.0, 4));
        for tile in &packets {
            check_packet(&scene, tile, &[true; 16]);
            walked.packet(&scene, tile);
        }
        // Streams pack runs of rays within a cone: coherent bundles with random origins.
        let bundles: Vec<Ray> = bundles(&mut rng, 40, 1.5).into_iter().flatten().collect();
        check_stream(&scene, &bundles);
        walked.stream(&scene, &bundles);
        // Coherent rays through the soup too.
        let tiles = camera_tiles([0.0, 0.0, 0.0], 3.0, 32, 2);
        check_tiles(&scene, &tiles, &mut rng);
    }
    walked.assert_all("random rays");
}

/// Axis-parallel rays (zero and negative-zero components), rays in a grid's plane, and origins
/// on the planes: the cases where the split distance is ±inf or the NaN of 0 * inf.
#[test]
fn axis_parallel_and_in_plane_rays_match_single_rays() {
    let mut rng = Rng::new(13);
    let cases = Intersector::ALL.map(|k| (true, k));
    for (aap, k) in cases
        .into_iter()
        .chain([(false, Intersector::TriaccelPluecker)])
    {
        let scene = build_with(procedural(), aap, k);
        for k in 0..40 {
            let axis = k % 3;
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let zero = if k % 4 < 2 { 0.0 } else { -0.0 };
            let tile: [Ray; 16] = std::array::from_fn(|i| {
                let mut o = [0; 3].map(|_| rng.range(-2.5, 2.5));
                // Half the lanes start on a grid line / plane of the procedural scene.
                if i % 2 == 0 {
                    o[(axis + 1) % 3] = [-2.0, 2.0, 0.0][k % 3];
                }
                if i % 4 == 0 {
                    o[(axis + 2) % 3] = 0.0;
                }
                let mut d = [zero; 3];
                d[axis] = sign;
                if i % 3 == 0 {
                    d[(axis + 1) % 3] = 0.25 * sign;
                }
                Ray::new(o, d)
            });
            check_packet(&scene, &tile, &[true; 16]);
            check_stream(&scene, &tile);
        }
        // In-plane rays: origin in the grid plane z = -2, direction with z = 0.
        let tile: [Ray; 16] = std::array::from_fn(|i| {
            let o = [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), -2.0];
            let d = [1.0, if i % 2 == 0 { 0.5 } else { 0.25 }, 0.0];
            Ray::new(o, d)
        });
        check_packet(&scene, &tile, &[true; 16]);
    }
}

#[test]
fn finite_tfar_and_tnear_match_single_rays() {
    for k in Intersector::ALL {
        let mut rng = Rng::new(14);
        let scene = build(procedural(), k);
        for tile in camera_tiles([0.0, 0.0, 0.0], 4.5, 32, 2) {
            let t: [Ray; 16] = std::array::from_fn(|i| Ray {
                tnear: rng.range(0.0, 3.0),
                tfar: rng.range(3.0, 6.0),
                ..tile[i]
            });
            check_packet(&scene, &t, &[true; 16]);
            check_stream(&scene, &t);
        }
    }
}

#[test]
fn all_lanes_inactive_or_invalid() {
    for k in Intersector::ALL {
        let scene = build(procedural(), k);
        let tile = camera_tile([0.0, 0.0, 4.0], [0.0; 3], 28, 28, 64);
        check_packet(&scene, &tile, &[false; 16]);
        let poisoned: [Ray; 16] = std::array::from_fn(|i| poison(i, tile[i]));
        check_packet(&scene, &poisoned, &[true; 16]);
        check_stream(&scene, &poisoned);
        check_stream(&scene, &[]);
    }
}

fn real_scene(name: &str, aap: bool, intersector: Intersector) -> Option<Scene> {
    let path = scene_file(name)?;
    let mut s = Scene::new();
    s.add_obj(path).unwrap();
    let opts = BuildOptions {
        axis_aligned_path: aap,
        intersector,
        ..BuildOptions::default()
    };
    s.build(&opts).unwrap();
    Some(s)
}

fn scene_box(scene: &Scene) -> ([f32; 3], f32) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for m in scene.meshes() {
        for v in m.vertices().unwrap() {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
    }
    let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let r = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f32::max);
    (c, r)
}

fn check_real(name: &str, aap: bool, intersector: Intersector, seed: u64) {
    let Some(scene) = real_scene(name, aap, intersector) else {
        return;
    };
    let mut rng = Rng::new(seed);
    let (c, r) = scene_box(&scene);
    // Views centred on the box and on two vertices (sparse scenes can be empty at the centre).
    let v = scene.meshes()[0].vertices().unwrap();
    let mut tiles = camera_tiles(c, 0.75 * r, 64, 4);
    tiles.extend(camera_tiles(v[v.len() / 3], 0.3 * r, 64, 4));
    tiles.extend(camera_tiles(v[2 * v.len() / 3], 0.3 * r, 64, 4));
    // The views must actually see the model, or the comparisons below would prove little.
    let seen = tiles
        .iter()
        .flatten()
        .filter(|r| scene.intersect1(r, 0).unwrap().is_hit())
        .count();
    assert!(seen * 20 > tiles.len() * 16, "{name}: only {seen} hits");
    eprintln!("{name}: {seen} of {} camera rays hit", tiles.len() * 16);
    check_tiles(&scene, &tiles, &mut rng);
    let light = [c[0] + r, c[1] + 1.5 * r, c[2] + r];
    for tile in tiles.iter().step_by(3) {
        let (rays, valid) = shadow_tile(&scene, tile, light);
        check_packet(&scene, &rays, &valid);
    }
    // Random rays about the box's centre, each packet in one octant (so that the packet walk
    // traces every lane that meets the box).
    let mut walked = Walked::default();
    for tile in octant_packets(&mut rng, 40, 0.5 * r, 1) {
        let tile = tile.map(|ray| Ray {
            org: [0, 1, 2].map(|k| ray.org[k] + c[k]),
            ..ray
        });
        check_packet(&scene, &tile, &[true; 16]);
        walked.packet(&scene, &tile);
    }
    walked.assert_all(name);
}

#[test]
fn bunny_packets_match_single_rays() {
    for k in Intersector::ALL {
        check_real("bunny.obj", true, k, 21);
    }
}

#[test]
fn sponza_column_packets_match_single_rays() {
    for k in Intersector::ALL {
        check_real("sponza_column.obj", true, k, 22);
    }
    check_real(
        "sponza_column.obj",
        false,
        Intersector::TriaccelPluecker,
        23,
    );
}

/// Fuzz finding (mesh_trace): a ray starting a denormal's width off a triangle's vertex. The
/// kernel reports t = 0 for that triangle by rounding, but it lies in a cell the ray's interval
/// does not reach. Packets used to test every active lane in every leaf any lane reached, so
/// with other lanes in the packet they reported the hit the single ray (rightly) never tests.
#[test]
fn rounding_hit_outside_a_lanes_cells_is_not_reported_by_packets_alone() {
    let v = [
        [0.0, 0.0, -9.588486e-38],
        [0.0, 0.0, 1.0],
        [1.0, 8.0, 0.0],
        [1.0, 0.0, 0.0],
    ];
    for k in Intersector::ALL {
        let mesh = Mesh::new(&v, &[[1, 2, 0], [2, 3, 0]]).unwrap();
        let mut scene = Scene::new();
        scene.add_mesh(mesh).unwrap();
        let mut opts = BuildOptions::default();
        opts.kd.traversal_cost = 1.1754944e-38;
        opts.kd.intersection_cost = 16.0;
        opts.intersector = k;
        scene.build(&opts).unwrap();
        fuzz_packet(&scene);
    }
}

/// Fuzz finding (mesh_trace): a ray whose direction components are denormals (their
/// reciprocals overflow to infinity, so every split crossing is infinite) and whose `tfar` is
/// `f32::MAX`. Widening that end by the slack made it infinite, the infinite crossings then
/// counted as inside the interval, and the packet walk (which ends a lane once its `tfar` lies
/// in the current cell) and the single-ray walk (which visited the cells "at infinity") reported
/// different hits. Distances now end at `single::T_LIMIT`, a little below `f32::MAX`.
#[test]
fn denormal_direction_with_tfar_max_matches_single_rays() {
    let v: Vec<[f32; 3]> = [
        0.0,
        0.0,
        8.0,
        1.0,
        42.0,
        0.0,
        1.0,
        1.1939514e-38,
        0.0,
        1.0,
        -63.0,
        0.0,
        0.0,
        2.3509886e-38,
        -60.5,
        -60.5,
        0.0,
        0.0,
    ]
    .chunks(3)
    .map(|c| [c[0], c[1], c[2]])
    .collect();
    let idx = [
        1, 3, 0, 0, 0, 4, 2, 4, 3, 2, 0, 1, 4, 0, 2, 3, 3, 4, 3, 1, 4, 5, 0, 0, 3, 2, 4, 0, 2, 5,
        4, 0, 2, 4, 3, 0,
    ];
    let tris: Vec<[u32; 3]> = idx.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let d = 1e-45f32;
    let r = |org: [f32; 3], tfar: f32| Ray {
        org,
        tnear: d,
        dir: [d; 3],
        tfar,
    };
    let found = [
        r([0.0, 0.0, d], d),
        r([d; 3], d),
        r([d; 3], f32::MAX),
        r([d; 3], d),
    ];
    let mut tile = [Ray::default(); 16];
    tile[..4].copy_from_slice(&found);
    let valid: [bool; 16] = std::array::from_fn(|i| i < 4);
    for k in Intersector::ALL {
        let mut scene = Scene::new();
        scene.add_mesh(Mesh::new(&v, &tris).unwrap()).unwrap();
        let mut opts = BuildOptions::default();
        opts.kd.traversal_cost = 0.03125095;
        opts.kd.intersection_cost = 3.4028235e38;
        opts.kd.max_depth = 61;
        opts.kd.max_leaf_size = 99;
        opts.intersector = k;
        scene.build(&opts).unwrap();
        check_packet(&scene, &tile, &valid);
        check_stream(&scene, &found);
    }
}

fn fuzz_packet(scene: &Scene) {
    let ray = Ray {
        org: [1.0, 4.2322335e-37, 1e-45],
        tnear: 0.0,
        dir: [9.0664986e24, 0.5, 0.5],
        tfar: 0.5,
    };
    // The fuzzer's packet, as found: the other lanes take the traversal into the cell below
    // z = 0, where the triangle is.
    let r = |org: [f32; 3], tnear: f32, dir: [f32; 3], tfar: f32| Ray {
        org,
        tnear,
        dir,
        tfar,
    };
    let big = f32::MAX;
    let min = f32::MIN_POSITIVE;
    let found = [
        r([-9.0, 0.0, big], -0.0, [1.0, 0.0, 0.0], 1.0),
        r([1.0, 0.0, 0.0], -63.0, [1.0, 0.0, 0.0], -0.0),
        ray,
        r([0.5; 3], 0.5, [0.5; 3], 0.5),
        r([0.5; 3], 0.5, [0.5; 3], 0.5),
        r([0.5; 3], 0.5, [0.5; 3], 0.5),
        r([0.5; 3], min, [0.5, big, 0.0], f32::INFINITY),
        r([0.0; 3], min, [min, 0.0, 0.0], 0.0),
        r([0.0; 3], 0.0, [0.0, big, 0.0], f32::INFINITY),
        r([0.0; 3], 0.0, [0.0, -1e-40, 0.0], 0.0),
        r([0.0; 3], 0.0, [0.0, min, 0.0], 0.0),
        r([0.0, 1e-20, 0.0], 0.0, [0.0; 3], 0.0),
        r([min, min, 0.0], 0.0, [0.0; 3], 0.0),
        r([0.0; 3], min, [-1.0, 0.0, f32::NAN], 0.0),
        r([-1e38, 0.0, 0.0], 0.0, [0.0; 3], 0.0),
        r([0.5; 3], 0.5, [0.5; 3], 0.5),
    ];
    let tile = found;
    let valid: [bool; 16] = std::array::from_fn(|i| i < 15);
    check_packet(scene, &tile, &valid);
    check_stream(scene, &tile[..15]);
}
