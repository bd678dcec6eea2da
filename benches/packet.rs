//! The paper's workload: 1024x1024 primary rays in 4x4 tiles plus one shadow ray per hit toward
//! a point light, 2 threads; Mrays/s (primary + shadow rays) and frames per second, medians of
//! runs. For each ISA this CPU has (one child process per `KDRAY_ISA` value, since the choice is
//! per process): packets (`intersect16`/`occluded16`), single rays, streams; mailbox on/off;
//! axis-aligned path on/off; for Bunny and sponza_column. Also: how packets with mixed direction
//! signs are best traced (sub-packets per octant vs single rays), on ambient-occlusion rays.
//!
//! `cargo bench --bench packet` (add `--features stats` for the mailbox counters; the counters
//! cost time, so take speeds from a run without them). Environment: `KDRAY_SCENES` (scene
//! folder), `KDRAY_BENCH_RUNS` (runs per figure, default 5), `KDRAY_ISA` (only that ISA),
//! `KDRAY_BENCH_SIZE` (image side, default 1024), `KDRAY_BENCH_ONLY` (words the figure's label,
//! e.g. "bunny.obj aap=true Packet mailbox=true", must contain).

#[path = "common/mod.rs"]
mod common;
use common::{View, scenes_dir};
use kdray::traverse::{packet, stats};
use kdray::{BuildOptions, Hit, HitPacket16, Ray, RayPacket16, Scene, flags};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

const THREADS: usize = 2;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Mode {
    Packet,
    Single,
    Stream,
}

/// Per frame: rays traced, and the primitive id seen by each pixel (for agreement checks).
struct Frame {
    rays: u64,
    prims: Vec<u32>,
}

/// Renders one frame with `THREADS` threads; `prims` is filled when `record`.
fn render(scene: &Scene, view: &View, mode: Mode, f: u32, record: bool) -> Frame {
    let next = AtomicUsize::new(0);
    let rays = AtomicUsize::new(0);
    let n = view.tiles();
    let prims: Vec<std::sync::atomic::AtomicU32> = if record {
        (0..n * 16)
            .map(|_| std::sync::atomic::AtomicU32::new(0))
            .collect()
    } else {
        Vec::new()
    };
    const CHUNK: usize = 64; // tiles a thread takes at once
    std::thread::scope(|s| {
        for _ in 0..THREADS {
            s.spawn(|| {
                let mut count = 0usize;
                let mut stream_rays = Vec::with_capacity(CHUNK * 16);
                let mut stream_hits = Vec::with_capacity(CHUNK * 16);
                let mut shadow = Vec::with_capacity(CHUNK * 16);
                let mut occ = Vec::with_capacity(CHUNK * 16);
                loop {
                    let start = next.fetch_add(CHUNK, Ordering::Relaxed);
                    if start >= n {
                        break;
                    }
                    let end = (start + CHUNK).min(n);
                    let put = |t: usize, i: usize, h: &Hit| {
                        if record {
                            prims[t * 16 + i].store(h.prim_id, Ordering::Relaxed);
                        }
                    };
                    match mode {
                        Mode::Packet => {
                            for t in start..end {
                                let tile = view.tile(t);
                                let mut rp = RayPacket16::default();
                                for (i, r) in tile.iter().enumerate() {
                                    rp.set(i, r);
                                }
                                let mut hp = HitPacket16::default();
                                scene.intersect16(&[true; 16], &rp, &mut hp, f).unwrap();
                                let mut valid = [false; 16];
                                let mut sp = RayPacket16::default();
                                for i in 0..16 {
                                    let h = hp.get(i);
                                    put(t, i, &h);
                                    if h.is_hit() {
                                        valid[i] = true;
                                        sp.set(i, &view.shadow(&tile[i], &h));
                                    }
                                }
                                let mut o = [false; 16];
                                scene.occluded16(&valid, &sp, &mut o, f).unwrap();
                                count += 16 + valid.iter().filter(|&&v| v).count();
                            }
                        }
                        Mode::Single => {
                            for t in start..end {
                                for (i, r) in view.tile(t).iter().enumerate() {
                                    let h = scene.intersect1(r, f).unwrap();
                                    put(t, i, &h);
                                    count += 1;
                                    if h.is_hit() {
                                        scene.occluded1(&view.shadow(r, &h), f).unwrap();
                                        count += 1;
                                    }
                                }
                            }
                        }
                        Mode::Stream => {
                            stream_rays.clear();
                            for t in start..end {
                                stream_rays.extend_from_slice(&view.tile(t));
                            }
                            stream_hits.clear();
                            stream_hits.resize(stream_rays.len(), Hit::MISS);
                            scene
                                .intersect_stream(&stream_rays, &mut stream_hits, f)
                                .unwrap();
                            shadow.clear();
                            for (k, (r, h)) in stream_rays.iter().zip(&stream_hits).enumerate() {
                                put(start + k / 16, k % 16, h);
                                if h.is_hit() {
                                    shadow.push(view.shadow(r, h));
                                }
                            }
                            occ.clear();
                            occ.resize(shadow.len(), false);
                            scene.occluded_stream(&shadow, &mut occ, f).unwrap();
                            count += stream_rays.len() + shadow.len();
                        }
                    }
                }
                rays.fetch_add(count, Ordering::Relaxed);
            });
        }
    });
    Frame {
        rays: rays.load(Ordering::Relaxed) as u64,
        prims: prims.into_iter().map(|p| p.into_inner()).collect(),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Ambient-occlusion rays: from each primary hit one ray in a random direction (mixed signs
/// within a packet), length 0.3 of the scene; returns the packets and their valid lanes.
fn ao_packets(scene: &Scene, view: &View) -> Vec<(RayPacket16, [bool; 16])> {
    let mut seed = 0x9E3779B97F4A7C15u64;
    let mut rnd = move || {
        seed ^= seed >> 12;
        seed ^= seed << 25;
        seed ^= seed >> 27;
        (seed.wrapping_mul(0x2545F4914F6CDD1D) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let r = view.eps * 1e4;
    let mut out = Vec::new();
    for t in (0..view.tiles()).step_by(4) {
        let tile = view.tile(t);
        let mut rp = RayPacket16::default();
        let mut valid = [false; 16];
        for (i, ray) in tile.iter().enumerate() {
            let h = scene.intersect1(ray, 0).unwrap();
            if h.is_hit() {
                let p = [0, 1, 2].map(|k| ray.org[k] + h.t * ray.dir[k]);
                let d = [rnd(), rnd(), rnd()];
                rp.set(
                    i,
                    &Ray {
                        org: p,
                        tnear: view.eps,
                        dir: d,
                        tfar: 0.3 * r,
                    },
                );
                valid[i] = true;
            }
        }
        if valid.iter().any(|&v| v) {
            out.push((rp, valid));
        }
    }
    out
}

/// One figure: a scene (with the axis-aligned path on or off), a mode and trace flags.
struct Config<'a> {
    name: &'static str,
    aap: bool,
    scene: &'a Scene,
    view: View,
    mode: Mode,
    flags: u32,
    label: String,
    secs: Vec<f64>,
    rays: u64,
}

fn child() {
    let runs = env_usize("KDRAY_BENCH_RUNS", 5);
    let size = env_usize("KDRAY_BENCH_SIZE", 1024) as u32;
    let isa = kdray::kernels::isa_name();
    // `KDRAY_BENCH_ONLY="bunny aap=true Packet"`: only figures whose label has every word.
    let only: Vec<String> = std::env::var("KDRAY_BENCH_ONLY")
        .unwrap_or_default()
        .split_whitespace()
        .map(String::from)
        .collect();
    let mut scenes = Vec::new();
    for name in ["bunny.obj", "sponza_column.obj"] {
        let path = scenes_dir().join(name);
        if !path.is_file() {
            println!(
                "skipped: scene {} not found (set KDRAY_SCENES)",
                path.display()
            );
            continue;
        }
        for aap in [true, false] {
            let mut scene = Scene::new();
            scene.add_obj(&path).unwrap();
            let opts = BuildOptions {
                axis_aligned_path: aap,
                ..BuildOptions::default()
            };
            scene.build(&opts).unwrap();
            if aap {
                let info = scene.info().unwrap();
                println!(
                    "{isa:7} {name:18} tree: {} nodes, {} leaves, {} references ({:.2} per triangle), depth {}",
                    info.nodes,
                    info.leaves,
                    info.references,
                    info.references as f64 / info.triangles as f64,
                    info.max_depth
                );
            }
            scenes.push((name, aap, scene));
        }
    }
    let mut configs = Vec::new();
    for (name, aap, scene) in &scenes {
        let view = View::framing(scene, size);
        let reference = render(scene, &view, Mode::Single, 0, true);
        for (mode, f) in [
            (Mode::Packet, flags::DEFAULT),
            (Mode::Packet, flags::MAILBOX),
            (Mode::Stream, flags::DEFAULT),
            (Mode::Stream, flags::MAILBOX),
            (Mode::Single, flags::DEFAULT),
        ] {
            let label = format!(
                "{name} aap={aap} {mode:?} mailbox={}",
                f & flags::MAILBOX != 0
            );
            if !only.iter().all(|w| label.contains(w.as_str())) {
                continue;
            }
            let check = render(scene, &view, mode, f, true);
            let differ = check
                .prims
                .iter()
                .zip(&reference.prims)
                .filter(|(a, b)| a != b)
                .count();
            let mb = if f & flags::MAILBOX != 0 {
                "on "
            } else {
                "off"
            };
            let mut counters = String::new();
            if stats::ENABLED && mode == Mode::Packet {
                // Counters are per thread: count a single-threaded pass, primary and shadow
                // packets apart.
                let fmt = |what: &str, s: stats::TraceStats, rays: usize| {
                    format!(
                        "\n    {what}: {} rays, {} packets, {:.1} nodes and {:.1} packet-triangle tests per packet, {} skipped by mailbox ({:.1}%)",
                        rays,
                        s.packets,
                        s.packet_nodes as f64 / s.packets.max(1) as f64,
                        s.packet_tests as f64 / s.packets.max(1) as f64,
                        s.mailbox_skips,
                        100.0 * s.mailbox_skips as f64
                            / (s.packet_tests + s.mailbox_skips).max(1) as f64,
                    )
                };
                let (mut primary, mut shadow) =
                    (stats::TraceStats::default(), stats::TraceStats::default());
                let mut shadow_rays = 0;
                stats::take();
                for t in 0..view.tiles() {
                    // The primary packet's counters are complete when its hits are seen.
                    let mut s = stats::TraceStats::default();
                    let rays = common::trace_tile(scene, &view, t, f, |i, _| {
                        if i == 0 {
                            s = stats::take();
                        }
                    });
                    let z = stats::take();
                    shadow_rays += rays as usize - 16;
                    for (a, b) in [(&mut primary, s), (&mut shadow, z)] {
                        a.packets += b.packets;
                        a.packet_tests += b.packet_tests;
                        a.mailbox_skips += b.mailbox_skips;
                        a.packet_nodes += b.packet_nodes;
                        a.packet_rays_single += b.packet_rays_single;
                    }
                }
                counters = fmt("primary", primary, view.tiles() * 16)
                    + &fmt("shadow", shadow, shadow_rays);
            }
            configs.push(Config {
                name,
                aap: *aap,
                scene,
                view,
                mode,
                flags: f,
                label: format!("{:6} mailbox {mb}", format!("{mode:?}").to_lowercase()),
                secs: Vec::new(),
                rays: check.rays,
            });
            if !counters.is_empty() || differ != 0 {
                println!(
                    "{isa:7} {name:18} aap {:3} {}: {differ} pixels differ from single{counters}",
                    if *aap { "on" } else { "off" },
                    configs.last().unwrap().label
                );
            }
        }
    }
    // Rounds over all figures, one frame each, so that the machine's drift hits every figure
    // alike; then medians.
    for c in configs.iter_mut() {
        render(c.scene, &c.view, c.mode, c.flags, false);
    }
    for _ in 0..runs {
        for c in configs.iter_mut() {
            let t = Instant::now();
            render(c.scene, &c.view, c.mode, c.flags, false);
            c.secs.push(t.elapsed().as_secs_f64());
        }
    }
    for c in configs {
        let s = median(c.secs);
        println!(
            "{isa:7} {:18} aap {:3} {}  {:7.2} Mrays/s  {:6.2} fps",
            c.name,
            if c.aap { "on" } else { "off" },
            c.label,
            c.rays as f64 / s / 1e6,
            1.0 / s
        );
    }
    // Mixed-sign packets: sub-packets per octant of at least `min` lanes, the rest single rays.
    if let Some((name, _, scene)) = scenes.first()
        && only.iter().all(|w| "bunny mixed".contains(w.as_str()))
    {
        let view = View::framing(scene, size);
        let ao = ao_packets(scene, &view);
        let lanes: usize = ao
            .iter()
            .map(|(_, v)| v.iter().filter(|&&x| x).count())
            .sum();
        let mins = [1u32, 2, 4, 8, 17];
        let mut secs = vec![Vec::new(); mins.len()];
        for _ in 0..runs {
            for (k, &min) in mins.iter().enumerate() {
                packet::set_mixed_sign_min_lanes(min);
                let t = Instant::now();
                let next = AtomicUsize::new(0);
                std::thread::scope(|s| {
                    for _ in 0..THREADS {
                        s.spawn(|| {
                            loop {
                                let k = next.fetch_add(16, Ordering::Relaxed);
                                if k >= ao.len() {
                                    break;
                                }
                                for (rp, valid) in &ao[k..(k + 16).min(ao.len())] {
                                    let mut o = [false; 16];
                                    scene.occluded16(valid, rp, &mut o, 0).unwrap();
                                }
                            }
                        });
                    }
                });
                secs[k].push(t.elapsed().as_secs_f64());
            }
        }
        packet::set_mixed_sign_min_lanes(packet::DEFAULT_MIXED_MIN_LANES);
        for (k, min) in mins.iter().enumerate() {
            println!(
                "{isa:7} {name:18} mixed-sign AO packets, octant sub-packets of >= {min:2} lanes (else single rays): {:7.2} Mrays/s",
                lanes as f64 / median(secs[k].clone()) / 1e6
            );
        }
    }
}

fn main() {
    if std::env::var_os("KDRAY_BENCH_CHILD").is_some() {
        child();
        return;
    }
    let isas = common::child_isas();
    println!(
        "kdray packet bench: {}x{} primary rays in 4x4 tiles + shadow rays, {THREADS} threads, median of {} runs",
        env_usize("KDRAY_BENCH_SIZE", 1024),
        env_usize("KDRAY_BENCH_SIZE", 1024),
        env_usize("KDRAY_BENCH_RUNS", 5)
    );
    for isa in &isas {
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .env("KDRAY_ISA", isa)
            .env("KDRAY_BENCH_CHILD", "1")
            .status()
            .unwrap();
        assert!(status.success(), "bench child for KDRAY_ISA={isa} failed");
    }
}
