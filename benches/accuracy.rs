//! The accuracy lab's chart: speed against accuracy, per intersector and kernel ISA, in one run,
//! beside Intel Embree 3's default and robust modes measured in the same run on the same probes
//! and rays against the same reference.
//!
//! Per contestant: each kdray method on each ISA (one child process per `KDRAY_ISA` value, since
//! the choice is per process), and Embree 3 in one more child, with its default scene flags
//! (`embree3`) and `RTC_SCENE_FLAG_ROBUST` (`embree3-robust`), both `RTC_BUILD_QUALITY_HIGH`, on
//! the ISA Embree picks for this CPU (`rtcNewDevice(NULL)`):
//! - seam leak rate: rays from inside closed welded meshes through every vertex, edge midpoint
//!   and a random point per edge that get out (an 82k-triangle icosphere at the origin through
//!   single rays and packets; and the stability suite's 30 placements, 0..1e5 from the origin,
//!   scales 1e-3..1e4, single rays);
//! - rays from outside: through the same icosphere's vertices and edges from 10 to 10^4 edge
//!   lengths away (a camera's rays, long against the triangles), single rays; one that is not
//!   blocked by the near side has slipped through a seam;
//! - false hits: rays aimed outside a triangle by 0.02 in barycentrics (well-conditioned, far,
//!   grazing, sliver, tiny, huge cases) that are reported; false misses likewise inside;
//! - t error in ulps against the f64 reference (median, 99th percentile, max) of hits on rays
//!   aimed inside, on well-conditioned random rays, rays 1e3..1e5 from the origin and grazing
//!   rays (1e-6..1e-1 rad);
//! - speed: Mrays/s on the Bunny primary + shadow workload (1024x1024 primary rays in 4x4
//!   packets, one shadow ray per hit to a point light, 2 threads, as benches/packet.rs), through
//!   packets and through single rays; median of `KDRAY_BENCH_RUNS` (default 5) frames.
//!
//! Every contestant goes through the same code (the `Tracer` trait): the probes and cases come
//! from the same seeds, each scene holds the same triangles (one scene per single-triangle
//! case), and the frames use the same camera, shadow rays and threads. Embree is traced with
//! `rtcIntersect1`/`rtcOccluded1` and `rtcIntersect16`/`rtcOccluded16` (primary packets with
//! `RTC_INTERSECT_CONTEXT_FLAG_COHERENT`, as benches/embree.sh), through the hand-written
//! binding in `benches/common/embree.rs`. Differences left in: Embree counts a hit for
//! `tnear < t <= tfar`, kdray for `tnear <= t <= tfar` (no ray here has a hit at its tnear);
//! neither library runs with flush-to-zero / denormals-are-zero here (benches/embree.sh sets
//! both for both; Embree recommends it for speed), so each speed is as a default thread gets it.
//!
//! Embree is not linked: it is loaded at run time (`libembree3.so.3`, then `libembree3.so`, or
//! the file `KDRAY_EMBREE_LIB` names). Where it is not installed the bench says
//! `accuracy: Embree 3 not found (apt-get install libembree-dev); its points are left out` and
//! measures kdray alone; `KDRAY_NO_EMBREE=1` leaves Embree out on purpose.
//!
//! Prints a markdown table of every figure and writes `docs/accuracy.svg` and
//! `docs/accuracy.png`: speed (packets) on x, seam leak rate (log, zero drawn at a floor) in
//! one panel, far-from-origin t error p99 (log) in the other, a labelled point per method/ISA
//! (kdray's circles, Embree's triangles).
//!
//! `cargo bench --bench accuracy`. Environment: `KDRAY_ISA` (only that ISA of kdray's),
//! `KDRAY_SCENES` (scene folder), `KDRAY_BENCH_RUNS`, `KDRAY_BENCH_SMOKE=1` (tiny image, few
//! probes, one round: seconds; charts go to the target directory, not docs/), `KDRAY_FONT` (a
//! TTF file for the chart text; default DejaVu Sans, Debian package fonts-dejavu-core),
//! `KDRAY_NO_EMBREE=1`, `KDRAY_EMBREE_LIB`. Every run saves its figures at full precision to
//! `target/tmp/accuracy-figures.txt` (`-smoke.txt` in smoke mode); `KDRAY_ACCURACY_REPLOT=<that
//! file>` prints the table and draws the charts from it again without measuring (in smoke
//! mode, to the target directory).

#[path = "common/mod.rs"]
mod common;
use common::View;
#[path = "../tests/common/closed.rs"]
mod closed;
#[path = "common/embree.rs"]
mod embree;

use closed::{CaseRng, Kind};
use kdray::reference::plane_hit;
use kdray::{BuildOptions, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

const THREADS: usize = 2;
const METHODS: [Intersector; 4] = Intersector::ALL;
/// Where a zero leak rate is drawn on the log axis.
const LEAK_FLOOR: f64 = 1e-6;
/// Where a zero t error is drawn.
const ERR_FLOOR: f64 = 0.1;

fn smoke() -> bool {
    std::env::var_os("KDRAY_BENCH_SMOKE").is_some_and(|v| v != "0" && !v.is_empty())
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn scenes_dir() -> PathBuf {
    std::env::var_os("KDRAY_SCENES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes"))
}

fn short(m: Intersector) -> &'static str {
    match m {
        Intersector::TriaccelPluecker => "pluecker",
        Intersector::Watertight => "watertight",
        Intersector::MollerTrumbore => "moller",
        Intersector::TriaccelProjection => "projection",
    }
}

fn build(meshes: &[Mesh], method: Intersector) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m.clone()).unwrap();
    }
    let opts = BuildOptions {
        intersector: method,
        ..BuildOptions::default()
    };
    s.build(&opts)
        .unwrap_or_else(|e| panic!("build with {}: {e:?}", method.name()));
    s
}

/// What the measurements trace: a contestant's built scene (kdray's, or Embree's through
/// `benches/common/embree.rs`), so that every contestant gets the same probes, rays, reference
/// and harness.
trait Tracer: Sync {
    fn intersect1(&self, r: &Ray) -> Hit;
    fn occluded1(&self, r: &Ray) -> bool;
    /// The lanes `valid` of `rays` as one packet; `coherent` for a tile's primary rays.
    fn intersect16(&self, valid: &[bool; 16], rays: &[Ray; 16], coherent: bool) -> [Hit; 16];
    fn occluded16(&self, valid: &[bool; 16], rays: &[Ray; 16]) -> [bool; 16];
}

impl Tracer for Scene {
    #[inline]
    fn intersect1(&self, r: &Ray) -> Hit {
        Scene::intersect1(self, r, 0).unwrap()
    }
    #[inline]
    fn occluded1(&self, r: &Ray) -> bool {
        Scene::occluded1(self, r, 0).unwrap()
    }
    #[inline]
    fn intersect16(&self, valid: &[bool; 16], rays: &[Ray; 16], _coherent: bool) -> [Hit; 16] {
        let mut rp = RayPacket16::default();
        for i in 0..16 {
            if valid[i] {
                rp.set(i, &rays[i]);
            }
        }
        let mut hp = HitPacket16::default();
        Scene::intersect16(self, valid, &rp, &mut hp, 0).unwrap();
        std::array::from_fn(|i| hp.get(i))
    }
    #[inline]
    fn occluded16(&self, valid: &[bool; 16], rays: &[Ray; 16]) -> [bool; 16] {
        let mut rp = RayPacket16::default();
        for i in 0..16 {
            if valid[i] {
                rp.set(i, &rays[i]);
            }
        }
        let mut o = [false; 16];
        Scene::occluded16(self, valid, &rp, &mut o, 0).unwrap();
        o
    }
}

impl Tracer for embree::EmbreeScene<'_> {
    #[inline]
    fn intersect1(&self, r: &Ray) -> Hit {
        embree::EmbreeScene::intersect1(self, r)
    }
    #[inline]
    fn occluded1(&self, r: &Ray) -> bool {
        embree::EmbreeScene::occluded1(self, r)
    }
    #[inline]
    fn intersect16(&self, valid: &[bool; 16], rays: &[Ray; 16], coherent: bool) -> [Hit; 16] {
        embree::EmbreeScene::intersect16(self, valid, rays, coherent)
    }
    #[inline]
    fn occluded16(&self, valid: &[bool; 16], rays: &[Ray; 16]) -> [bool; 16] {
        embree::EmbreeScene::occluded16(self, valid, rays)
    }
}

/// Embree's contestants: its default scene flags and `RTC_SCENE_FLAG_ROBUST`, both built with
/// `RTC_BUILD_QUALITY_HIGH` (what benches/embree.sh compares kdray's SAH tree with).
const EMBREE_MODES: [(&str, u32); 2] = [
    ("embree3", 0),
    ("embree3-robust", embree::SCENE_FLAG_ROBUST),
];

// ---------------------------------------------------------------------------------------------
// Measurements (child process, one ISA)

/// Every figure of one method on one ISA.
#[derive(Clone, Debug, Default)]
struct Figures {
    isa: String,
    method: String,
    /// Icosphere (82k triangles at full size) at the origin: probes, leaks single, packets.
    seam_probes: u64,
    seam_leaks_single: u64,
    seam_leaks_packet: u64,
    /// All 30 placements of the stability suite, single rays.
    seam_all_probes: u64,
    seam_all_leaks: u64,
    /// Rays from outside the icosphere at the origin (long against its triangles, 10 to 10^4
    /// edge lengths away) through its vertices and edges, single rays: probes, leaks.
    long_probes: u64,
    long_leaks: u64,
    outside_rays: u64,
    false_hits: u64,
    inside_rays: u64,
    false_misses: u64,
    /// median, p99, max t error in ulps.
    t_random: [f64; 3],
    t_far: [f64; 3],
    t_grazing: [f64; 3],
    mrays_packet: f64,
    mrays_single: f64,
    /// Mrays per thread-CPU-second times the threads.
    cpu_packet: f64,
    cpu_single: f64,
}

impl Figures {
    fn to_line(&self) -> String {
        let s = |a: [f64; 3]| format!("{},{},{}", a[0], a[1], a[2]);
        format!(
            "ACCURACY\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            self.isa,
            self.method,
            self.seam_probes,
            self.seam_leaks_single,
            self.seam_leaks_packet,
            self.seam_all_probes,
            self.seam_all_leaks,
            self.long_probes,
            self.long_leaks,
            self.outside_rays,
            self.false_hits,
            self.inside_rays,
            self.false_misses,
            s(self.t_random),
            s(self.t_far),
            s(self.t_grazing),
            self.mrays_packet,
            self.mrays_single,
            self.cpu_packet,
            self.cpu_single
        )
    }

    fn from_line(line: &str) -> Option<Figures> {
        let f: Vec<&str> = line.strip_prefix("ACCURACY\t")?.split('\t').collect();
        let n = |i: usize| f[i].parse::<u64>().ok();
        let x = |i: usize| f[i].parse::<f64>().ok();
        let s = |i: usize| -> Option<[f64; 3]> {
            let v: Vec<f64> = f[i].split(',').filter_map(|c| c.parse().ok()).collect();
            (v.len() == 3).then(|| [v[0], v[1], v[2]])
        };
        (f.len() == 20).then_some(())?;
        Some(Figures {
            isa: f[0].into(),
            method: f[1].into(),
            seam_probes: n(2)?,
            seam_leaks_single: n(3)?,
            seam_leaks_packet: n(4)?,
            seam_all_probes: n(5)?,
            seam_all_leaks: n(6)?,
            long_probes: n(7)?,
            long_leaks: n(8)?,
            outside_rays: n(9)?,
            false_hits: n(10)?,
            inside_rays: n(11)?,
            false_misses: n(12)?,
            t_random: s(13)?,
            t_far: s(14)?,
            t_grazing: s(15)?,
            mrays_packet: x(16)?,
            mrays_single: x(17)?,
            cpu_packet: x(18)?,
            cpu_single: x(19)?,
        })
    }

    fn leak_rate(&self) -> f64 {
        self.seam_leaks_single as f64 / self.seam_probes.max(1) as f64
    }
}

fn intersect16_all(scene: &impl Tracer, rays: &[Ray]) -> Vec<Hit> {
    let mut out = Vec::with_capacity(rays.len());
    for chunk in rays.chunks(16) {
        let mut valid = [false; 16];
        let mut packet = [Ray::default(); 16];
        for (i, r) in chunk.iter().enumerate() {
            (valid[i], packet[i]) = (true, *r);
        }
        let hits = scene.intersect16(&valid, &packet, false);
        out.extend_from_slice(&hits[..chunk.len()]);
    }
    out
}

fn stats(mut v: Vec<f64>) -> [f64; 3] {
    if v.is_empty() {
        return [f64::NAN; 3];
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    [at(0.5), at(0.99), v[v.len() - 1]]
}

/// Every figure of the contestant whose scenes `build` makes; `bunny` (its meshes, not built)
/// for the speed.
fn measure<T: Tracer>(
    build: impl Fn(&[Mesh]) -> T,
    smoke: bool,
    bunny: Option<&Scene>,
    fig: &mut Figures,
) {
    let mut rng = CaseRng::new(2026);
    // Seams: the headline icosphere (6 levels: 81,920 triangles) at the origin.
    let ico = closed::icosphere(if smoke { 3 } else { 6 }, [0.0; 3], 1.0);
    let probes = ico.probes(1, &mut rng);
    let scene = build(&[ico.mesh()]);
    fig.seam_probes = probes.len() as u64;
    fig.seam_leaks_single = probes
        .iter()
        .filter(|r| !scene.intersect1(r).is_hit())
        .count() as u64;
    fig.seam_leaks_packet = intersect16_all(&scene, &probes)
        .iter()
        .filter(|h| !h.is_hit())
        .count() as u64;
    // Rays from outside, long against the triangles (a camera's), through the same icosphere's
    // vertices and edges; a ray that gets past the near side's seams (not blocked within a
    // fifth of the radius past its target) leaked.
    for ratio in [10.0, 100.0, 1e3, 1e4] {
        for p in ico.outside_probes(if smoke { 0 } else { 1 }, ratio, &mut rng) {
            let d = p.ray.dir.map(f64::from);
            let len = closed::dot(d, d).sqrt();
            let r = Ray {
                tfar: (1.0 + 0.2 * ico.radius / len) as f32,
                ..p.ray
            };
            fig.long_probes += 1;
            fig.long_leaks += !scene.intersect1(&r).is_hit() as u64;
        }
    }
    // The suite's placements.
    let placements = if smoke {
        vec![(1e5, 1e4)]
    } else {
        closed::placements()
    };
    for (offset, scale) in placements {
        let c = closed::center_at(offset);
        for m in [
            closed::icosphere(4, c, scale),
            closed::subdivided_cube(20, c, scale),
            closed::uv_sphere(36, c, scale),
        ] {
            let probes = m.probes(1, &mut rng);
            let scene = build(&[m.mesh()]);
            fig.seam_all_probes += probes.len() as u64;
            fig.seam_all_leaks += probes
                .iter()
                .filter(|r| !scene.intersect1(r).is_hit())
                .count() as u64;
        }
    }
    // Single triangles.
    let per_kind = if smoke { 20 } else { 1500 };
    let mut errors: std::collections::HashMap<Kind, Vec<f64>> = Default::default();
    // Per kind: rays aimed outside, false hits, rays aimed inside, false misses.
    let mut by_kind: Vec<(Kind, [u64; 4])> = Vec::new();
    for kind in [
        Kind::WellConditioned,
        Kind::Far,
        Kind::Grazing,
        Kind::Sliver,
        Kind::Tiny,
        Kind::Huge,
    ] {
        let before = [
            fig.outside_rays,
            fig.false_hits,
            fig.inside_rays,
            fig.false_misses,
        ];
        for _ in 0..per_kind {
            let case = closed::case(kind, &mut rng);
            let scene = build(&[Mesh::new(&case.tri, &[[0, 1, 2]]).unwrap()]);
            for r in &case.rays {
                let h = scene.intersect1(r);
                let Some((t, u, v)) = plane_hit(r.org, r.dir, case.tri) else {
                    continue;
                };
                let m = u.min(v).min(1.0 - u - v);
                if t < 0.0 {
                    continue;
                }
                if m <= -0.5 * closed::AIM_MARGIN {
                    fig.outside_rays += 1;
                    fig.false_hits += h.is_hit() as u64;
                } else if m >= 0.5 * closed::AIM_MARGIN {
                    fig.inside_rays += 1;
                    fig.false_misses += !h.is_hit() as u64;
                    if h.is_hit() {
                        let e = (f64::from(h.t) - t).abs() / closed::ulp32(t);
                        errors.entry(kind).or_default().push(e);
                    }
                }
            }
        }
        let after = [
            fig.outside_rays,
            fig.false_hits,
            fig.inside_rays,
            fig.false_misses,
        ];
        by_kind.push((kind, std::array::from_fn(|i| after[i] - before[i])));
    }
    let detail: Vec<String> = by_kind
        .iter()
        .map(|(k, c)| format!("{k:?} {}/{} hits, {}/{} misses", c[1], c[0], c[3], c[2]))
        .collect();
    println!(
        "{:7} {:10} false hits / misses by kind: {}",
        fig.isa,
        fig.method,
        detail.join("; ")
    );
    let mut take = |k: Kind| stats(errors.remove(&k).unwrap_or_default());
    fig.t_random = take(Kind::WellConditioned);
    fig.t_far = take(Kind::Far);
    fig.t_grazing = take(Kind::Grazing);
    // Speed.
    if let Some(bunny) = bunny {
        let scene = build(bunny.meshes());
        let size = if smoke {
            64
        } else {
            env_usize("KDRAY_BENCH_SIZE", 1024) as u32
        };
        let runs = if smoke {
            1
        } else {
            env_usize("KDRAY_BENCH_RUNS", 5)
        };
        let view = View::framing(bunny, size);
        let mut secs = [Vec::new(), Vec::new()];
        let mut cpu = [Vec::new(), Vec::new()];
        let mut rays = [0u64; 2];
        // Warm-up, then rounds alternating packets and single rays so that drift hits both.
        for packets in [true, false] {
            render(&scene, &view, packets);
        }
        for _ in 0..runs {
            for (k, packets) in [true, false].into_iter().enumerate() {
                let t = Instant::now();
                let (n, c) = render(&scene, &view, packets);
                secs[k].push(t.elapsed().as_secs_f64());
                cpu[k].push(c);
                rays[k] = n;
            }
        }
        let med = |v: &Vec<f64>| stats(v.clone())[0];
        fig.mrays_packet = rays[0] as f64 / med(&secs[0]) / 1e6;
        fig.mrays_single = rays[1] as f64 / med(&secs[1]) / 1e6;
        // Mrays per thread-CPU-second times the threads, as the README's `cpu` column.
        fig.cpu_packet = rays[0] as f64 / (med(&cpu[0]) / THREADS as f64) / 1e6;
        fig.cpu_single = rays[1] as f64 / (med(&cpu[1]) / THREADS as f64) / 1e6;
    } else {
        fig.mrays_packet = f64::NAN;
        fig.mrays_single = f64::NAN;
        fig.cpu_packet = f64::NAN;
        fig.cpu_single = f64::NAN;
    }
}

/// CPU time this thread has run, in ns (Linux schedstat), or `None` where there is none.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// One frame with `THREADS` threads; returns the rays traced and the CPU seconds the threads
/// ran (NaN if unknown): on a shared machine rays per CPU-second are steadier than wall time.
fn render(scene: &impl Tracer, view: &View, packets: bool) -> (u64, f64) {
    let next = AtomicUsize::new(0);
    let rays = AtomicUsize::new(0);
    let cpu_ns = std::sync::atomic::AtomicU64::new(0);
    let cpu_known = std::sync::atomic::AtomicBool::new(true);
    let n = (view.size as usize / 4).pow(2);
    const CHUNK: usize = 64;
    std::thread::scope(|s| {
        for _ in 0..THREADS {
            s.spawn(|| {
                let cpu0 = thread_cpu_ns();
                let mut count = 0;
                loop {
                    let start = next.fetch_add(CHUNK, Ordering::Relaxed);
                    if start >= n {
                        break;
                    }
                    for t in start..(start + CHUNK).min(n) {
                        let tile = view.tile(t);
                        if packets {
                            let hits = scene.intersect16(&[true; 16], &tile, true);
                            let mut valid = [false; 16];
                            let mut shadow = [Ray::default(); 16];
                            for i in 0..16 {
                                if hits[i].is_hit() {
                                    valid[i] = true;
                                    shadow[i] = view.shadow(&tile[i], &hits[i]);
                                }
                            }
                            std::hint::black_box(scene.occluded16(&valid, &shadow));
                            count += 16 + valid.iter().filter(|&&v| v).count();
                        } else {
                            for r in &tile {
                                let h = scene.intersect1(r);
                                count += 1;
                                if h.is_hit() {
                                    std::hint::black_box(scene.occluded1(&view.shadow(r, &h)));
                                    count += 1;
                                }
                            }
                        }
                    }
                }
                rays.fetch_add(count, Ordering::Relaxed);
                match (cpu0, thread_cpu_ns()) {
                    (Some(a), Some(b)) => {
                        cpu_ns.fetch_add(b.saturating_sub(a), Ordering::Relaxed);
                    }
                    _ => cpu_known.store(false, Ordering::Relaxed),
                }
            });
        }
    });
    let cpu = if cpu_known.load(Ordering::Relaxed) {
        cpu_ns.load(Ordering::Relaxed) as f64 * 1e-9
    } else {
        f64::NAN
    };
    (rays.load(Ordering::Relaxed) as u64, cpu)
}

/// The Bunny scene (its meshes, not built) for the speed, or `None` if it is not there.
fn bunny() -> Option<Scene> {
    let path = scenes_dir().join("bunny.obj");
    if path.is_file() {
        let mut s = Scene::new();
        s.add_obj(&path).unwrap();
        Some(s)
    } else {
        println!(
            "skipped: speed, scene {} not found (set KDRAY_SCENES)",
            path.display()
        );
        None
    }
}

/// kdray's contestants on the ISA `KDRAY_ISA` chose.
fn child() {
    let smoke = smoke();
    let isa = kdray::kernels::isa_name();
    let bunny = bunny();
    for method in METHODS {
        let t = Instant::now();
        let mut fig = Figures {
            isa: isa.into(),
            method: short(method).into(),
            ..Figures::default()
        };
        measure(|m| build(m, method), smoke, bunny.as_ref(), &mut fig);
        println!(
            "{isa:7} {:19} measured in {:.1} s",
            method.name(),
            t.elapsed().as_secs_f64()
        );
        println!("{}", fig.to_line());
    }
}

/// Embree's contestants, if it loads (its own ISA choice).
fn embree_child() {
    let api = match embree::Embree::load() {
        Ok(api) => api,
        Err(embree::LoadError::Disabled) => {
            println!(
                "accuracy: Embree 3 skipped (KDRAY_NO_EMBREE is set); its points are left out"
            );
            return;
        }
        Err(embree::LoadError::NotFound(why)) => {
            println!(
                "accuracy: Embree 3 not found (apt-get install libembree-dev); its points are left out"
            );
            println!("  ({why})");
            return;
        }
        Err(embree::LoadError::Unusable(why)) => {
            println!("accuracy: Embree 3 found but not usable ({why}); its points are left out");
            return;
        }
    };
    let smoke = smoke();
    let isa = api.isa();
    println!(
        "Embree {} loaded at run time, ISA {isa} (its own choice)",
        api.version()
    );
    let bunny = bunny();
    for (name, flags) in EMBREE_MODES {
        let t = Instant::now();
        let mut fig = Figures {
            isa: isa.into(),
            method: name.into(),
            ..Figures::default()
        };
        measure(
            |m| api.scene(m, flags, embree::BUILD_QUALITY_HIGH),
            smoke,
            bunny.as_ref(),
            &mut fig,
        );
        println!(
            "{isa:7} {name:19} measured in {:.1} s",
            t.elapsed().as_secs_f64()
        );
        println!("{}", fig.to_line());
    }
}

// ---------------------------------------------------------------------------------------------
// Table and chart (parent process)

fn pct(n: u64, d: u64) -> String {
    if d == 0 {
        "-".into()
    } else {
        format!("{:.3}% ({n}/{d})", 100.0 * n as f64 / d as f64)
    }
}

fn err3(a: [f64; 3]) -> String {
    let f = |x: f64| {
        if x.is_nan() {
            "-".into()
        } else if x < 100.0 {
            format!("{x:.1}")
        } else {
            format!("{x:.2e}")
        }
    };
    format!("{} / {} / {}", f(a[0]), f(a[1]), f(a[2]))
}

fn table(figs: &[Figures]) -> String {
    let mut s = String::new();
    s += "| method | ISA | Mrays/s packets (cpu) | Mrays/s single (cpu) | seam leaks, icosphere at origin, single | packets | seam leaks, 30 placements | leaks, rays from outside (10..10^4 edge lengths) | false hits | false misses | t error ulps random (median / p99 / max) | far from origin | grazing |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for f in figs {
        s += &format!(
            "| {} | {} | {:.2} ({:.2}) | {:.2} ({:.2}) | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            f.method,
            f.isa,
            f.mrays_packet,
            f.cpu_packet,
            f.mrays_single,
            f.cpu_single,
            pct(f.seam_leaks_single, f.seam_probes),
            pct(f.seam_leaks_packet, f.seam_probes),
            pct(f.seam_all_leaks, f.seam_all_probes),
            pct(f.long_leaks, f.long_probes),
            pct(f.false_hits, f.outside_rays),
            pct(f.false_misses, f.inside_rays),
            err3(f.t_random),
            err3(f.t_far),
            err3(f.t_grazing)
        );
    }
    s
}

/// Table and chart order: kdray's methods, then Embree's modes.
fn method_rank(m: &str) -> usize {
    METHODS
        .iter()
        .map(|&k| short(k))
        .chain(EMBREE_MODES.iter().map(|e| e.0))
        .position(|n| n == m)
        .unwrap_or(usize::MAX)
}

fn is_embree(m: &str) -> bool {
    EMBREE_MODES.iter().any(|e| e.0 == m)
}

fn method_color(m: &str) -> RGBColor {
    match m {
        "pluecker" => RGBColor(214, 39, 40),
        "watertight" => RGBColor(31, 119, 180),
        "moller" => RGBColor(44, 160, 44),
        "embree3" => RGBColor(255, 127, 14),
        "embree3-robust" => RGBColor(110, 70, 30),
        _ => RGBColor(148, 103, 189),
    }
}

/// A chart panel: its area, title, y axis name, the y drawn for zero, and the figure it plots.
type Panel<'a, DB> = (
    &'a DrawingArea<DB, Shift>,
    &'static str,
    &'static str,
    f64,
    fn(&Figures) -> f64,
);

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, figs: &[Figures]) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root
        .titled(
            "kdray intersectors and Embree 3 (default, robust): speed (Bunny primary + shadow, 4x4 packets, 2 threads) against accuracy",
            ("sans-serif", 20),
        )
        .map_err(e)?;
    let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
    // CPU-time speed where known: steadier than wall time on a shared machine.
    let cpu_known = figs.iter().all(|f| f.cpu_packet.is_finite());
    let speed = move |f: &Figures| {
        let x = if cpu_known {
            f.cpu_packet
        } else {
            f.mrays_packet
        };
        if x.is_finite() { x } else { 0.0 }
    };
    let xdesc = if cpu_known {
        "Mrays/s, packets (rays per thread-CPU-second x 2 threads)"
    } else {
        "Mrays/s, packets (wall clock, 2 threads)"
    };
    // Room on the right for the labels of the fastest points.
    let xmax = figs.iter().map(speed).fold(1.0, f64::max) * 1.3;
    let panels: [Panel<'_, DB>; 2] = [
        (
            &left,
            "seam leak rate (icosphere at the origin, vertex + edge probes)",
            "leaked probes / probes",
            LEAK_FLOOR,
            Figures::leak_rate,
        ),
        (
            &right,
            "t error p99, rays 1e3..1e5 from the origin",
            "ulps of t vs f64 reference",
            ERR_FLOOR,
            |f: &Figures| f.t_far[1],
        ),
    ];
    for (area, title, ydesc, floor, value) in panels {
        let ys: Vec<f64> = figs.iter().map(|f| value(f).max(floor)).collect();
        let ymax = ys.iter().copied().fold(floor * 10.0, f64::max) * 10.0;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..xmax, (floor / 2.0..ymax).log_scale())
            .map_err(e)?;
        let zero_label = move |y: &f64| {
            if *y <= floor * 1.001 && *y >= floor * 0.999 {
                "0".to_string()
            } else {
                format!("{y:.0e}")
            }
        };
        chart
            .configure_mesh()
            .x_desc(xdesc)
            .y_desc(ydesc)
            .y_label_formatter(&zero_label)
            .draw()
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, floor), (xmax, floor)],
                BLACK.mix(0.3),
            ))
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("zero (drawn at {floor:e})"),
                (xmax * 0.72, floor * 0.7),
                ("sans-serif", 12),
            )))
            .map_err(e)?;
        for (f, &y) in figs.iter().zip(&ys) {
            let c = method_color(&f.method);
            // Label offsets in pixels by ISA: the points of one method share a y. Embree's two
            // modes share an ISA and often a y (t error), so one is labelled above, one below.
            let dy = match (f.method.as_str(), f.isa.as_str()) {
                ("embree3", _) => -24,
                ("embree3-robust", _) => 20,
                (_, "avx512") => -16,
                (_, "avx2") => 4,
                (_, "sse4.1") => -28,
                _ => 16,
            };
            let label = Text::new(
                format!("{}/{}", f.method, f.isa),
                (8, dy),
                ("sans-serif", 12).into_font().color(&c),
            );
            // Embree's points are triangles, kdray's circles.
            if is_embree(&f.method) {
                let point = EmptyElement::at((speed(f), y))
                    + TriangleMarker::new((0, 0), 7, c.filled())
                    + label;
                chart.draw_series(std::iter::once(point)).map_err(e)?;
            } else {
                let point =
                    EmptyElement::at((speed(f), y)) + Circle::new((0, 0), 5, c.filled()) + label;
                chart.draw_series(std::iter::once(point)).map_err(e)?;
            }
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

fn font() -> Option<&'static [u8]> {
    let mut candidates: Vec<PathBuf> = std::env::var_os("KDRAY_FONT")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    for p in [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    ] {
        candidates.push(p.into());
    }
    candidates
        .iter()
        .find_map(|p| std::fs::read(p).ok())
        .map(|b| &*Box::leak(b.into_boxed_slice()))
}

fn charts(figs: &[Figures], smoke: bool) {
    let dir = if smoke {
        PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs")
    };
    let Some(bytes) = font() else {
        let msg = "no TTF font for the chart text: install DejaVu Sans (Debian: apt-get install fonts-dejavu-core) or set KDRAY_FONT";
        if smoke {
            println!("skipped: charts, {msg}");
            return;
        }
        panic!("{msg}");
    };
    if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
        panic!("the chart font is not a readable TTF");
    }
    let (w, h) = (1400, 620);
    let svg = dir.join(if smoke {
        "accuracy-smoke.svg"
    } else {
        "accuracy.svg"
    });
    let png = dir.join(if smoke {
        "accuracy-smoke.png"
    } else {
        "accuracy.png"
    });
    draw(SVGBackend::new(&svg, (w, h)).into_drawing_area(), figs).unwrap();
    draw(BitMapBackend::new(&png, (w, h)).into_drawing_area(), figs).unwrap();
    println!("wrote {} and {}", svg.display(), png.display());
}

fn main() {
    match std::env::var("KDRAY_ACCURACY_CHILD").as_deref() {
        Ok("embree") => return embree_child(),
        Ok(_) => return child(),
        Err(_) => {}
    }
    // `cargo bench` passes `--bench`; nothing else is taken from the command line.
    let smoke = smoke();
    let isas = common::child_isas();
    println!(
        "kdray accuracy bench{}: ISAs {isas:?}",
        if smoke { " (smoke)" } else { "" }
    );
    let mut figs = Vec::new();
    // Figures of an earlier run (the file below): the table and chart again, without measuring.
    if let Some(path) = std::env::var_os("KDRAY_ACCURACY_REPLOT") {
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("KDRAY_ACCURACY_REPLOT {}: {e}", path.to_string_lossy()));
        figs.extend(text.lines().filter_map(Figures::from_line));
        assert!(!figs.is_empty(), "no figures in {}", path.to_string_lossy());
        println!("figures read from {}", path.to_string_lossy());
    }
    let run_children = figs.is_empty();
    // One child per kdray ISA, then one for Embree (which picks its own ISA).
    let children = isas
        .iter()
        .map(|isa| (Some(isa.as_str()), "1"))
        .chain([(None, "embree")]);
    for (isa, kind) in children.filter(|_| run_children) {
        let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
        if let Some(isa) = isa {
            cmd.env("KDRAY_ISA", isa);
        }
        let out = cmd
            .env("KDRAY_ACCURACY_CHILD", kind)
            .stderr(std::process::Stdio::inherit())
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        for line in text.lines() {
            match Figures::from_line(line) {
                Some(f) => figs.push(f),
                None => println!("{line}"),
            }
        }
        assert!(
            out.status.success(),
            "accuracy child {} failed",
            isa.map_or("for Embree".to_string(), |i| format!("for KDRAY_ISA={i}"))
        );
    }
    // Method-major, so that the table reads one method at a time.
    let isa_order = ["avx512", "avx2", "sse4.1", "scalar"];
    figs.sort_by_key(|f| {
        (
            method_rank(&f.method),
            isa_order.iter().position(|&i| i == f.isa),
        )
    });
    // Every figure at full precision, for KDRAY_ACCURACY_REPLOT.
    let saved = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(if smoke {
        "accuracy-figures-smoke.txt"
    } else {
        "accuracy-figures.txt"
    });
    let lines: Vec<String> = figs.iter().map(Figures::to_line).collect();
    std::fs::write(&saved, lines.join("\n") + "\n").unwrap();
    println!();
    print!("{}", table(&figs));
    println!();
    println!("figures saved to {}", saved.display());
    charts(&figs, smoke);
}
