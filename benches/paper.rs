//! The paper's tables, re-measured on this machine (issue 6), and how cost grows with the scene.
//!
//! ```sh
//! cargo bench --bench paper -- table1         # kernel cost per ISA (ns and TSC ticks)
//! cargo bench --bench paper -- table2         # inverse mailbox off/on: fps, Bunny + stand-ins
//! cargo bench --bench paper --features stats -- table2   # + triangle tests the mailbox saved
//! cargo bench --bench paper -- table3         # axis-aligned path off/on: fps, architecture
//! cargo bench --bench paper -- growth         # build time, bytes/tri, Mrays/s vs triangles,
//!                                             # kdray and Embree 3; charts into docs/
//! cargo bench --bench paper -- --smoke        # everything, tiny, one round: seconds (CI)
//! ```
//!
//! No section named means all. Environment: `KDRAY_SCENES` (scene folder), `KDRAY_BENCH_RUNS`
//! (rounds per figure), `KDRAY_PAPER_SMOKE=1` (same as `--smoke`), `KDRAY_PAPER_NO_EMBREE=1`
//! (growth without the Embree side). Medians with [min..max] over the rounds; within a round
//! the variants of a figure run back to back, so the machine's drift hits them alike, and a
//! gain is the median of the per-round ratios.

#[path = "common/mod.rs"]
mod common;

use common::scenes;
use common::{Spread, View};
use kdray::kernels::cost::{self, CostTriangles};
use kdray::kernels::dispatch::{CpuFeatures, Isa};
use kdray::traverse::stats;
use kdray::{BuildOptions, Intersector, Mesh, Ray, RayPacket16, Scene, flags};
use std::path::PathBuf;
use std::time::Instant;

/// Sizes and rounds of a run: full, or the CI smoke mode.
#[derive(Clone, Copy)]
struct Cfg {
    smoke: bool,
    runs: usize,
    size: u32,
}

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let smoke = args.iter().any(|a| a == "--smoke")
        || std::env::var("KDRAY_PAPER_SMOKE").is_ok_and(|v| !v.is_empty() && v != "0");
    // cargo bench passes `--bench`; other dashed words are ours or ignored.
    let mut sections: Vec<&str> = args
        .iter()
        .filter(|a| !a.starts_with('-'))
        .map(String::as_str)
        .collect();
    if sections.is_empty() {
        sections = vec!["table1", "table2", "table3", "growth"];
    }
    let cfg = Cfg {
        smoke,
        runs: env_usize("KDRAY_BENCH_RUNS").unwrap_or(if smoke { 1 } else { 5 }),
        size: if smoke { 64 } else { 1024 },
    };
    println!(
        "kdray paper bench{}: {}",
        if smoke {
            " (SMOKE: tiny sizes, figures meaningless)"
        } else {
            ""
        },
        common::machine()
    );
    for s in sections {
        let t = Instant::now();
        match s {
            "table1" => table1(cfg),
            "table2" => table2(cfg),
            "table3" => table3(cfg),
            "growth" => growth(cfg),
            "scenes" => scene_counts(cfg),
            "charts" => redraw(cfg),
            other => panic!("unknown section {other:?}: table1, table2, table3, growth"),
        }
        println!("({s}: {:.1} s)\n", t.elapsed().as_secs_f64());
    }
}

fn build(mesh: Mesh, opts: &BuildOptions) -> (Scene, f64) {
    let mut scene = Scene::new();
    scene.add_mesh(mesh).unwrap();
    let t = Instant::now();
    scene.build(opts).unwrap();
    (scene, t.elapsed().as_secs_f64())
}

fn bunny() -> Option<Mesh> {
    let path = common::scenes_dir().join("bunny.obj");
    if !path.is_file() {
        println!(
            "skipped: scene {} not found (set KDRAY_SCENES)",
            path.display()
        );
        return None;
    }
    let mut s = Scene::new();
    s.add_obj(&path).unwrap();
    Some(s.meshes()[0].clone())
}

/// With `KDRAY_PAPER_IMAGES` set: a 256x256 picture of what `view` sees (shadowed pixels
/// darker), as `target/paper/<name>.png`.
fn picture(scene: &Scene, view: &View, name: &str) {
    if std::env::var_os("KDRAY_PAPER_IMAGES").is_none() {
        return;
    }
    let mut v = *view;
    v.size = 256;
    let mut shade = vec![0.1f32; 256 * 256];
    for t in 0..v.tiles() {
        let rays = v.tile(t);
        let mut hits = Vec::new();
        common::trace_tile(scene, &v, t, flags::DEFAULT, |i, h| hits.push((i, *h)));
        for (i, h) in hits {
            if !h.is_hit() {
                continue;
            }
            let d = common::normalize(rays[i].dir);
            let n = common::normalize(h.ng);
            let k = (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]).abs();
            let lit = !scene.occluded1(&v.shadow(&rays[i], &h), 0).unwrap();
            let (tx, ty) = ((t % 64) * 4 + i % 4, (t / 64) * 4 + i / 4);
            shade[ty * 256 + tx] = 0.15 + k * if lit { 0.8 } else { 0.25 };
        }
    }
    let safe: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    charts::snapshot(
        &common::out_dir().join(format!("{safe}.png")),
        256,
        256,
        &shade,
    );
}

/// A figure measured over rounds: one frame per variant per round.
struct Variant<'a> {
    scene: &'a Scene,
    view: View,
    flags: u32,
    secs: Vec<f64>,
    cpu: Vec<f64>,
    rays: u64,
}

/// Warm-up frame, then `runs` rounds over every variant in turn.
fn measure(variants: &mut [Variant], runs: usize) {
    for v in variants.iter_mut() {
        v.rays = common::render(v.scene, &v.view, v.flags).rays;
    }
    for _ in 0..runs {
        for v in variants.iter_mut() {
            let f = common::render(v.scene, &v.view, v.flags);
            v.secs.push(f.secs);
            v.cpu.push(f.cpu_secs);
        }
    }
}

fn fps(v: &Variant) -> Spread {
    Spread::of(&v.secs).map(|s| 1.0 / s)
}

/// `gain` on the CPU-time frame rates.
fn cpu_gain(a: &Variant, b: &Variant) -> String {
    let r: Vec<f64> = a.cpu.iter().zip(&b.cpu).map(|(x, y)| x / y).collect();
    if r.iter().all(|x| x.is_finite()) {
        Spread::of(&r).fmt(3)
    } else {
        "-".into()
    }
}

/// Frames per CPU-second of the tracing threads, times the threads (see `common::Frame`).
fn cpu_fps(v: &Variant) -> String {
    let s = Spread::of(&v.cpu);
    if s.median > 0.0 {
        format!("{:.2}", 1.0 / s.median)
    } else {
        "-".into()
    }
}

/// Median and range of `b / a` per round, in frames per second (so of `a.secs / b.secs`).
fn gain(a: &Variant, b: &Variant) -> Spread {
    let r: Vec<f64> = a.secs.iter().zip(&b.secs).map(|(x, y)| x / y).collect();
    Spread::of(&r)
}

/// Mailbox counters over one frame's packets (primary and shadow), one thread.
fn mailbox_counts(scene: &Scene, view: &View) -> Option<stats::TraceStats> {
    if !stats::ENABLED {
        return None;
    }
    stats::take();
    for t in 0..view.tiles() {
        common::trace_tile(scene, view, t, flags::MAILBOX, |_, _| {});
    }
    Some(stats::take())
}

// ------------------------------------------------------------------------------------------
// Table 2: inverse mailboxing

fn table2(cfg: Cfg) {
    println!(
        "== Table 2: inverse mailboxing off/on, {0}x{0} primary rays in 4x4 packets + a shadow ray \
         per hit toward one point light, {1} threads, median fps of {2} rounds [min..max]",
        cfg.size,
        common::THREADS,
        cfg.runs
    );
    let base = bunny();
    // (label, paper's triangles, paper's fps off/on, mesh)
    let mut meshes: Vec<(String, &str, &str, Mesh)> = Vec::new();
    if let Some(b) = &base {
        meshes.push(("Bunny (real)".into(), "69k", "33.6 / 36.9", b.clone()));
    }
    let (along, around) = if cfg.smoke { (120, 32) } else { (1700, 254) };
    meshes.push((
        "Dragon stand-in: knotted scaly tube".into(),
        "863k",
        "11.3 / 12.4",
        scenes::knot_tube(along, around),
    ));
    let (sub_base, levels) = match (&base, cfg.smoke) {
        (Some(b), false) => (b.clone(), 2),
        _ => (scenes::torus_of(2000), 1),
    };
    let buddha_label = if base.is_some() && !cfg.smoke {
        "Buddha stand-in: Bunny x16, displaced"
    } else {
        "Buddha stand-in: torus x4, displaced"
    };
    meshes.push((
        buddha_label.into(),
        "1087k",
        "17.9 / 22.1",
        scenes::subdivide(&sub_base, levels, 0.002),
    ));
    let mut built = Vec::new();
    for (label, ptris, pfps, mesh) in meshes {
        let (scene, secs) = build(mesh, &BuildOptions::default());
        let info = scene.info().unwrap();
        println!(
            "  {label}: {} triangles, built in {:.2} s, {:.2} references/tri",
            info.triangles,
            secs,
            info.references as f64 / info.triangles as f64
        );
        let view = View::framing(&scene, cfg.size);
        picture(&scene, &view, &label);
        built.push((label, ptris, pfps, scene, view));
    }
    if stats::ENABLED {
        // Counters cost time: this run gives them alone; the fps come from a run without.
        println!(
            "\n(feature `stats`: triangle-test counters only, one thread, primary and shadow packets, mailbox on)\n"
        );
        println!(
            "| scene | triangles | packets | packet-triangle tests made | skipped by the mailbox | saved |"
        );
        println!("|---|---|---|---|---|---|");
        for (label, _, _, scene, view) in &built {
            let s = mailbox_counts(scene, view).unwrap();
            println!(
                "| {label} | {} | {} | {} | {} | {:.1}% |",
                scene.info().unwrap().triangles,
                s.packets,
                s.packet_tests,
                s.mailbox_skips,
                100.0 * s.mailbox_skips as f64 / (s.packet_tests + s.mailbox_skips).max(1) as f64
            );
        }
        return;
    }
    let mut variants: Vec<Variant> = Vec::new();
    for (_, _, _, scene, view) in &built {
        for f in [flags::DEFAULT, flags::MAILBOX] {
            variants.push(Variant {
                scene,
                view: *view,
                flags: f,
                secs: Vec::new(),
                cpu: Vec::new(),
                rays: 0,
            });
        }
    }
    measure(&mut variants, cfg.runs);
    println!("\n(triangle tests saved: `cargo bench --bench paper --features stats -- table2`)\n");
    println!(
        "| scene | triangles | fps, mailbox off | fps, mailbox on | on / off (per round) | Mrays/s on | cpu fps off / on | cpu on / off (per round) | paper: tris, fps off / on (4 threads, Core 2, 2007) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (k, (label, ptris, pfps, scene, _)) in built.iter().enumerate() {
        let (off, on) = (&variants[2 * k], &variants[2 * k + 1]);
        println!(
            "| {label} | {} | {} | {} | {} | {:.1} | {} / {} | {} | {ptris}, {pfps} |",
            scene.info().unwrap().triangles,
            fps(off).fmt(2),
            fps(on).fmt(2),
            gain(off, on).fmt(3),
            on.rays as f64 * fps(on).median / 1e6,
            cpu_fps(off),
            cpu_fps(on),
            cpu_gain(off, on),
        );
    }
}

/// Triangle counts of the generated scenes, without building them.
fn scene_counts(cfg: Cfg) {
    let full = !cfg.smoke;
    let aa = |m: &Mesh| {
        let n = m
            .triangles()
            .unwrap()
            .iter()
            .filter(|t| common::is_axis_aligned(t.map(|i| m.vertices().unwrap()[i as usize])))
            .count();
        100.0 * n as f64 / m.triangle_count() as f64
    };
    let list: Vec<(&str, Mesh)> = vec![
        ("Dragon stand-in", scenes::knot_tube(1700, 254)),
        (
            "Conference stand-in",
            scenes::conference(if full { 282_000 } else { 20_000 }),
        ),
        (
            "Soda Hall stand-in",
            if full {
                scenes::building(7, 22, 8)
            } else {
                scenes::building(1, 2, 2)
            },
        ),
    ];
    for (name, m) in &list {
        println!(
            "  {name}: {} triangles, {:.1}% axis-aligned",
            m.triangle_count(),
            aa(m)
        );
    }
}

// ------------------------------------------------------------------------------------------
// Table 3: the axis-aligned path

fn table3(cfg: Cfg) {
    println!(
        "== Table 3: axis-aligned kernel path off/on (BuildOptions::axis_aligned_path), {0}x{0} \
         primary rays in 4x4 packets + shadow rays, {1} threads, median fps of {2} rounds [min..max]",
        cfg.size,
        common::THREADS,
        cfg.runs
    );
    // (label, paper's triangles and fps off/on, mesh, camera: eye, look-at, light; or framing)
    type Cam = Option<([f32; 3], [f32; 3], [f32; 3])>;
    let mut scenes_: Vec<(String, &str, Mesh, Cam)> = Vec::new();
    let path = common::scenes_dir().join("sponza_column.obj");
    if path.is_file() {
        let mut s = Scene::new();
        s.add_obj(&path).unwrap();
        scenes_.push((
            "sponza_column (real)".into(),
            "-",
            s.meshes()[0].clone(),
            None,
        ));
    } else {
        println!(
            "skipped: scene {} not found (set KDRAY_SCENES)",
            path.display()
        );
    }
    scenes_.push((
        "Conference stand-in: furnished room".into(),
        "282k, - / 28.9 (+5.8%)",
        scenes::conference(if cfg.smoke { 20_000 } else { 282_000 }),
        Some(([15.2, 1.7, 9.0], [6.0, 0.8, 3.0], [8.0, 2.9, 5.0])),
    ));
    let (floors, nx, nz) = if cfg.smoke { (1, 2, 2) } else { (7, 22, 8) };
    // A room of row 0 on floor `floors / 2`, seen from inside, its door (to the corridor) behind.
    let (x0, y0) = ((nx / 2) as f32 * 4.0, (floors / 2) as f32 * 3.0);
    scenes_.push((
        "Soda Hall stand-in: furnished building".into(),
        "2195k, 23.3 / 32.4 (+39%)",
        scenes::building(floors, nx, nz),
        Some((
            [x0 + 3.6, y0 + 1.6, 4.6],
            [x0 + 0.5, y0 + 0.7, 0.3],
            [x0 + 2.0, y0 + 2.8, 2.5],
        )),
    ));
    let mut built = Vec::new();
    for (label, paper, mesh, cam) in scenes_ {
        let mut pair = Vec::new();
        for aap in [false, true] {
            let opts = BuildOptions {
                axis_aligned_path: aap,
                ..BuildOptions::default()
            };
            let (scene, secs) = build(mesh.clone(), &opts);
            if aap {
                let info = scene.info().unwrap();
                println!(
                    "  {label}: {} triangles, {} axis-aligned, built in {:.2} s",
                    info.triangles, info.axis_aligned_triangles, secs
                );
            }
            pair.push(scene);
        }
        let view = match cam {
            Some((eye, at, light)) => View::look_at(eye, at, light, 10.0, cfg.size),
            None => View::framing(&pair[0], cfg.size),
        };
        picture(&pair[1], &view, &label);
        built.push((label, paper, pair, view));
    }
    let mut variants: Vec<Variant> = Vec::new();
    for (_, _, pair, view) in &built {
        for scene in pair {
            variants.push(Variant {
                scene,
                view: *view,
                flags: flags::DEFAULT,
                secs: Vec::new(),
                cpu: Vec::new(),
                rays: 0,
            });
        }
    }
    measure(&mut variants, cfg.runs);
    println!();
    println!(
        "| scene | triangles | axis-aligned triangles | primary rays hitting one (of hits) | fps, path off | fps, path on | on / off (per round) | cpu fps off / on | cpu on / off (per round) | paper: tris, fps off / on |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (k, (label, paper, pair, view)) in built.iter().enumerate() {
        let (off, on) = (&variants[2 * k], &variants[2 * k + 1]);
        let scene = &pair[1];
        let info = scene.info().unwrap();
        // Which primary rays end on an axis-aligned triangle (one pass, one thread).
        let mesh = &scene.meshes()[0];
        let (mut hits, mut aa) = (0u64, 0u64);
        for t in 0..view.tiles() {
            common::trace_tile(scene, view, t, flags::DEFAULT, |_, h| {
                if h.is_hit() {
                    hits += 1;
                    let tri = mesh.triangles().unwrap()[h.prim_id as usize];
                    if common::is_axis_aligned(tri.map(|i| mesh.vertices().unwrap()[i as usize])) {
                        aa += 1;
                    }
                }
            });
        }
        let rays = view.tiles() as f64 * 16.0;
        println!(
            "| {label} | {} | {:.1}% | {:.1}% ({:.1}%) | {} | {} | {} | {} / {} | {} | {paper} |",
            info.triangles,
            100.0 * info.axis_aligned_triangles as f64 / info.triangles as f64,
            100.0 * aa as f64 / rays,
            100.0 * aa as f64 / hits.max(1) as f64,
            fps(off).fmt(2),
            fps(on).fmt(2),
            gain(off, on).fmt(3),
            cpu_fps(off),
            cpu_fps(on),
            cpu_gain(off, on),
        );
    }
}

// ------------------------------------------------------------------------------------------
// Table 1: kernel cost

/// The intersectors Table 1 measures: all of them.
const INTERSECTORS: &[Intersector] = &Intersector::ALL;

/// The paper's Pentium 4 clocks per triangle for 16 rays: (hit, miss) for axis-aligned and
/// general triangles with its method, and the older Plücker and projection tests of its ref. [5].
const PAPER_P4: &str = "axis-aligned 384 hit / 184 miss, general 460 / 240; older Plücker test \
                        590 / 310, projection test 620 / 420";

/// 16 coherent rays (a 4x4 tile) along +z, from z = 0.
fn table1_packet() -> RayPacket16 {
    let mut p = RayPacket16::default();
    for i in 0..16 {
        let (x, y) = ((i % 4) as f32, (i / 4) as f32);
        let r = Ray::new(
            [0.01 * x, 0.01 * y, 0.0],
            [0.002 * (x - 1.5), 0.002 * (y - 1.5), 1.0],
        );
        p.set(i, &r);
    }
    p
}

/// `n` large triangles, far to near (so that every one is a closer hit, and records it), each
/// covering the packet; tilted (`general`) or facing z exactly. `miss` moves them aside, so
/// every ray fails the aperture test.
fn table1_triangles(n: usize, general: bool, miss: bool) -> Vec<[glam::Vec3; 3]> {
    (0..n)
        .map(|k| {
            let z = 10.0 + (n - k) as f32 * 0.01;
            let off = if miss { 50.0 } else { 0.0 };
            let corner = |x: f32, y: f32| {
                let dz = if general { 0.3 * x + 0.2 * y } else { 0.0 };
                glam::Vec3::new(x + off, y, z + dz)
            };
            [corner(-5.0, -5.0), corner(5.0, -5.0), corner(0.0, 5.0)]
        })
        .collect()
}

fn table1(cfg: Cfg) {
    // 512 records = 24 KiB: hot in L1 (the loop is over many triangles, not one).
    let n = 512;
    let passes = if cfg.smoke { 4 } else { 2000 };
    let reps = if cfg.smoke { 1 } else { 11 };
    println!(
        "== Table 1: one 16-ray packet against one triangle (closest hit), data hot in L1 ({n} \
         triangles x {passes} passes per measurement, median of {reps} [min..max]); ns from the \
         wall clock and from the thread's CPU time (/proc/thread-self/schedstat: leaves out time \
         the thread was preempted), ticks from the time-stamp counter (rdtsc: a constant nominal \
         rate on this CPU, not core cycles; wall time, so preemption included)"
    );
    println!("paper (Pentium 4, core clocks): {PAPER_P4}");
    let rays = table1_packet();
    let cpu = CpuFeatures::detect();
    // (label, general?, miss?, axis_aligned_path)
    let cases = [
        ("all hit, general", true, false, true),
        ("all hit, axis-aligned", false, false, true),
        ("all hit, axis-aligned, path off", false, false, false),
        ("all miss, general", true, true, true),
        ("all miss, axis-aligned", false, true, true),
        ("all miss, axis-aligned, path off", false, true, false),
    ];
    let paper = |label: &str| match label {
        "all hit, general" => "460",
        "all hit, axis-aligned" => "384",
        "all miss, general" => "240",
        "all miss, axis-aligned" => "184",
        _ => "-",
    };
    println!();
    println!(
        "| intersector | ISA (calls per packet) | case | ns per packet-triangle test (wall) | ns per test (thread CPU time) | TSC ticks per test (wall) | paper P4 clocks |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut ghz = Vec::new();
    for &ix in INTERSECTORS {
        for isa in Isa::ALL {
            if !cpu.has(isa) {
                println!(
                    "| {} | {} | - | (not on this CPU) | | | |",
                    ix.name(),
                    isa.name()
                );
                continue;
            }
            let calls = match isa {
                Isa::Scalar => "16 x 1-wide",
                Isa::Sse41 => "4 x 4-wide",
                Isa::Avx2 => "2 x 8-wide",
                Isa::Avx512 => "1 x 16-wide",
            };
            for (label, general, miss, aap) in cases {
                let tris = CostTriangles::new(ix, &table1_triangles(n, general, miss)).unwrap();
                assert_eq!(tris.axis_aligned() == n, !general);
                // Warm-up: caches, and the core's clock up.
                cost::run(isa, &tris, &rays, passes, aap).unwrap();
                let (mut ns, mut ticks, mut cpu_ns) = (Vec::new(), Vec::new(), Vec::new());
                for _ in 0..reps {
                    let c0 = common::thread_cpu();
                    let r = cost::run(isa, &tris, &rays, passes, aap).unwrap();
                    if let (Some(a), Some(b)) = (c0, common::thread_cpu()) {
                        cpu_ns.push(1e9 * (b - a) / r.tests as f64);
                    }
                    let expect = if miss { 0 } else { 16 * r.tests };
                    assert_eq!(
                        r.lane_hits, expect,
                        "{label}: the packet must all hit / miss"
                    );
                    ns.push(1e9 * r.seconds / r.tests as f64);
                    if let Some(t) = r.tsc {
                        ticks.push(t as f64 / r.tests as f64);
                        ghz.push(t as f64 / r.seconds / 1e9);
                    }
                }
                let ticks = if ticks.is_empty() {
                    "-".into()
                } else {
                    Spread::of(&ticks).fmt(0)
                };
                let cpu_ns = if cpu_ns.is_empty() {
                    "-".into()
                } else {
                    Spread::of(&cpu_ns).fmt(2)
                };
                println!(
                    "| {} | {} ({calls}) | {label} | {} | {cpu_ns} | {ticks} | {} |",
                    ix.name(),
                    isa.name(),
                    Spread::of(&ns).fmt(2),
                    paper(label)
                );
            }
        }
    }
    if !ghz.is_empty() {
        println!(
            "\nTSC rate measured against the wall clock: {:.3} GHz",
            Spread::of(&ghz).median
        );
    }
}

// ------------------------------------------------------------------------------------------
// Growth: build time, memory and trace speed against triangle count

/// One size of the family, kdray side (Rust API) and Embree side (the C++ bench).
#[derive(Default, Clone)]
struct Point {
    tris: u64,
    kd_build: Option<Spread>, // seconds
    kd_bytes: f64,
    kd_mrays: Option<Spread>, // Rust bench camera
    // From benches/embree.sh, same rays for both libraries:
    em_build: Option<Spread>, // seconds, rtcCommitScene, HIGH
    em_bytes: f64,
    em_mrays: Option<Spread>,
    kd_mrays_c: Option<Spread>, // kdray in the Embree bench (C API)
    kd_build_c: Option<f64>,
    // Mrays per thread-CPU-second x threads (Embree bench): less sensitive to other load.
    kd_cpu_c: Option<f64>,
    em_cpu: Option<f64>,
    // Animation (the Embree bench's --refit), seconds per frame: vertices updated, then
    // kdray's FAST build, its REFIT with both structures and with the wide BVH alone, and
    // Embree's refit; and Embree's MEDIUM build.
    kd_fast: Option<f64>,
    kd_refit: Option<f64>,
    kd_refit_wide: Option<f64>,
    em_refit: Option<f64>,
    em_medium: Option<f64>,
}

fn growth(cfg: Cfg) {
    let sizes: &[u32] = if cfg.smoke {
        &[2_000, 8_000]
    } else {
        &[10_000, 30_000, 100_000, 300_000, 1_000_000, 2_000_000]
    };
    println!(
        "== Growth: bumpy tori of {} .. {} triangles (procedural); build with all cores ({}), \
         trace {}x{} packets + shadow rays, {} threads",
        sizes[0],
        sizes[sizes.len() - 1],
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        cfg.size,
        cfg.size,
        common::THREADS,
    );
    let size = cfg.size;
    let out = common::out_dir();
    let mut points = Vec::new();
    let mut objs = Vec::new();
    for &n in sizes {
        let mesh = scenes::torus_of(n);
        let builds = if cfg.smoke {
            1
        } else if n >= 1_000_000 {
            3
        } else {
            5
        };
        let obj = out.join(format!("torus_{}.obj", mesh.triangle_count()));
        if !obj.is_file() {
            scenes::write_obj(&mesh, &obj);
        }
        objs.push(obj);
        let mut scene = Scene::new();
        scene.add_mesh(mesh).unwrap();
        let mut secs = Vec::new();
        for _ in 0..builds {
            let t = Instant::now();
            scene.build(&BuildOptions::default()).unwrap();
            secs.push(t.elapsed().as_secs_f64());
        }
        let info = scene.info().unwrap();
        let view = View::framing(&scene, size);
        let mut v = [Variant {
            scene: &scene,
            view,
            flags: flags::DEFAULT,
            secs: Vec::new(),
            cpu: Vec::new(),
            rays: 0,
        }];
        measure(&mut v, cfg.runs);
        let rays = v[0].rays as f64;
        let p = Point {
            tris: info.triangles,
            kd_build: Some(Spread::of(&secs)),
            kd_bytes: info.bytes_total as f64 / info.triangles as f64,
            kd_mrays: Some(Spread::of(&v[0].secs).map(|s| rays / s / 1e6)),
            ..Point::default()
        };
        println!(
            "  {} tris: kdray build {} ms ({builds} builds), {:.1} B/tri, {} Mrays/s",
            p.tris,
            p.kd_build.unwrap().map(|s| 1e3 * s).fmt(1),
            p.kd_bytes,
            p.kd_mrays.unwrap().fmt(2)
        );
        points.push(p);
    }
    if std::env::var_os("KDRAY_PAPER_NO_EMBREE").is_none() {
        embree_side(cfg, &objs, &mut points);
    }
    println!();
    println!(
        "| triangles | kdray build ms | kdray B/tri | Embree 3 HIGH build ms (rtcCommitScene) | Embree B/tri | kdray Mrays/s (C API, Embree bench) | Embree Mrays/s (rtcIntersect16) | cpu Mrays/s: kdray / Embree | kdray Mrays/s (this bench's camera) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let ms = |s: Option<Spread>| s.map_or("-".into(), |s| s.map(|x| 1e3 * x).fmt(1));
    let mr = |s: Option<Spread>| s.map_or("-".into(), |s| s.fmt(2));
    for p in &points {
        println!(
            "| {} | {} | {:.1} | {} | {} | {} | {} | {} / {} | {} |",
            p.tris,
            ms(p.kd_build),
            p.kd_bytes,
            ms(p.em_build),
            if p.em_bytes > 0.0 {
                format!("{:.1}", p.em_bytes)
            } else {
                "-".into()
            },
            mr(p.kd_mrays_c),
            mr(p.em_mrays),
            p.kd_cpu_c.map_or("-".into(), |x| format!("{x:.2}")),
            p.em_cpu.map_or("-".into(), |x| format!("{x:.2}")),
            mr(p.kd_mrays),
        );
    }
    println!();
    println!(
        "| triangles | kdray FAST rebuild | kdray REFIT (both) | kdray REFIT (wide BVH alone) | Embree refit | Embree MEDIUM build |"
    );
    println!("|---|---|---|---|---|---|");
    let ms1 = |x: Option<f64>| x.map_or("-".into(), |x| format!("{:.1}", 1e3 * x));
    for p in &points {
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            p.tris,
            ms1(p.kd_fast),
            ms1(p.kd_refit),
            ms1(p.kd_refit_wide),
            ms1(p.em_refit),
            ms1(p.em_medium)
        );
    }
    // Growth exponents: time ~ N^k; N log N over this range fits k a little above 1.
    let fit_from = |from: u64, f: &dyn Fn(&Point) -> Option<f64>| {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.tris >= from)
            .filter_map(|p| f(p).map(|y| (p.tris as f64, y)))
            .collect();
        (pts.len() >= 2).then(|| common::growth_exponent(&pts))
    };
    let fit = |f: &dyn Fn(&Point) -> Option<f64>| fit_from(0, f);
    let nlogn = |from: u64| {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.tris >= from)
            .map(|p| (p.tris as f64, p.tris as f64 * (p.tris as f64).ln()))
            .collect();
        (pts.len() >= 2).then(|| common::growth_exponent(&pts))
    };
    let show = |k: Option<f64>| k.map_or("-".into(), |k| format!("{k:.3}"));
    println!();
    // Small scenes carry fixed costs (threads, allocation): also fit the large end alone.
    let big = if cfg.smoke { 0 } else { 100_000 };
    for from in [0, big] {
        println!(
            "growth exponent k of build time ~ N^k (least squares on log-log, sizes >= {from}): \
             kdray {}, Embree HIGH {}; a pure N log N over these sizes gives {}",
            show(fit_from(from, &|p| p.kd_build.map(|s| s.median))),
            show(fit_from(from, &|p| p.em_build.map(|s| s.median))),
            show(nlogn(from))
        );
    }
    println!(
        "trace cost (seconds per ray ~ N^k): kdray {} (C API, same rays as Embree) / {} (this \
         bench's camera), Embree {}",
        show(fit(&|p| p.kd_mrays_c.map(|s| 1.0 / s.median))),
        show(fit(&|p| p.kd_mrays.map(|s| 1.0 / s.median))),
        show(fit(&|p| p.em_mrays.map(|s| 1.0 / s.median))),
    );
    println!(
        "trace cost in CPU time (seconds per ray ~ N^k): kdray {}, Embree {}",
        show(fit(&|p| p.kd_cpu_c.map(|x| 1.0 / x))),
        show(fit(&|p| p.em_cpu.map(|x| 1.0 / x))),
    );
    save(&points, &out.join(growth_file(cfg)));
    charts::draw(&points_for_charts(&points), &chart_dir(cfg));
}

fn growth_file(cfg: Cfg) -> &'static str {
    if cfg.smoke {
        "growth-smoke.tsv"
    } else {
        "growth.tsv"
    }
}

fn chart_dir(cfg: Cfg) -> PathBuf {
    if cfg.smoke {
        common::out_dir()
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs")
    }
}

/// The medians of a growth run, so that `charts` can redraw without re-measuring.
fn save(points: &[Point], path: &std::path::Path) {
    let m = |s: Option<Spread>| s.map_or(f64::NAN, |s| s.median);
    let mut t = String::from(
        "tris\tkd_build_s\tkd_bytes\tem_build_s\tem_bytes\tkd_mrays_c\tem_mrays\tkd_mrays\tkd_cpu_c\tem_cpu\tkd_fast_s\tkd_refit_s\tkd_refit_wide_s\tem_refit_s\tem_medium_s\n",
    );
    let o = |x: Option<f64>| x.unwrap_or(f64::NAN);
    for p in points {
        t += &format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
            p.tris,
            m(p.kd_build),
            p.kd_bytes,
            m(p.em_build),
            p.em_bytes,
            m(p.kd_mrays_c),
            m(p.em_mrays),
            m(p.kd_mrays),
            o(p.kd_cpu_c),
            o(p.em_cpu),
            o(p.kd_fast),
            o(p.kd_refit),
            o(p.kd_refit_wide),
            o(p.em_refit),
            o(p.em_medium)
        );
    }
    std::fs::write(path, t).unwrap();
    println!("  medians saved to {}", path.display());
}

/// `charts`: redraws the growth charts from the last growth run's saved medians.
fn redraw(cfg: Cfg) {
    let path = common::out_dir().join(growth_file(cfg));
    let Ok(text) = std::fs::read_to_string(&path) else {
        println!(
            "skipped: {} not found (run the growth section first)",
            path.display()
        );
        return;
    };
    let one = |x: f64| {
        (!x.is_nan()).then_some(Spread {
            median: x,
            min: x,
            max: x,
        })
    };
    let points: Vec<Point> = text
        .lines()
        .skip(1)
        .map(|l| {
            let mut f: Vec<f64> = l
                .split('\t')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            f.resize(15, f64::NAN);
            let opt = |x: f64| (!x.is_nan()).then_some(x);
            Point {
                tris: f[0] as u64,
                kd_build: one(f[1]),
                kd_bytes: f[2],
                em_build: one(f[3]),
                em_bytes: if f[4].is_nan() { 0.0 } else { f[4] },
                kd_mrays_c: one(f[5]),
                em_mrays: one(f[6]),
                kd_mrays: one(f[7]),
                kd_build_c: None,
                kd_cpu_c: opt(f[8]),
                em_cpu: opt(f[9]),
                kd_fast: opt(f[10]),
                kd_refit: opt(f[11]),
                kd_refit_wide: opt(f[12]),
                em_refit: opt(f[13]),
                em_medium: opt(f[14]),
            }
        })
        .collect();
    charts::draw(&points_for_charts(&points), &chart_dir(cfg));
}

/// Runs `benches/embree.sh` on the same meshes (OBJ) and merges its `RESULT` lines.
fn embree_side(cfg: Cfg, objs: &[PathBuf], points: &mut [Point]) {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/embree.sh");
    let list: Vec<String> = objs.iter().map(|p| p.display().to_string()).collect();
    let rounds = cfg.runs.to_string();
    let mut cmd = std::process::Command::new("bash");
    cmd.arg(&script)
        .args(["--obj", &list.join(",")])
        .args(["--no-medium", "--no-obj-check", "--no-single", "--refit"])
        .args(["--rounds", &rounds, "--size", &cfg.size.to_string()])
        .args(["--build-rounds", if cfg.smoke { "1" } else { "3" }]);
    println!("  Embree side: {cmd:?}");
    let out = match cmd.output() {
        Ok(o) if o.status.success() => o,
        Ok(o) => {
            println!(
                "  skipped: the Embree bench failed ({}): {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            return;
        }
        Err(e) => {
            println!("  skipped: cannot run {}: {e}", script.display());
            return;
        }
    };
    let text = String::from_utf8_lossy(&out.stdout);
    for line in text.lines().filter(|l| l.starts_with("RESULT ")) {
        let kv: std::collections::HashMap<&str, &str> = line
            .split_whitespace()
            .filter_map(|w| w.split_once('='))
            .collect();
        let num = |k: &str| kv.get(k).and_then(|v| v.parse::<f64>().ok());
        let Some(tris) = num("tris") else { continue };
        let Some(p) = points.iter_mut().find(|p| p.tris as f64 == tris) else {
            continue;
        };
        let spread = |m: &str, lo: &str, hi: &str, scale: f64| {
            Some(Spread {
                median: num(m)? * scale,
                min: num(lo)? * scale,
                max: num(hi)? * scale,
            })
        };
        let is = |k: &str, v: &str| kv.get(k) == Some(&v);
        if line.starts_with("RESULT build ") && is("lib", "embree") && is("quality", "high") {
            p.em_build = spread("commit_ms", "commit_ms_min", "commit_ms_max", 1e-3);
            p.em_bytes = num("bytes_per_tri").unwrap_or(0.0);
        } else if line.starts_with("RESULT build ")
            && is("lib", "embree")
            && is("quality", "medium")
        {
            p.em_medium = num("commit_ms").map(|x| x * 1e-3);
        } else if line.starts_with("RESULT build ") && is("lib", "kdray") {
            p.kd_build_c = num("build_ms").map(|x| x * 1e-3);
        } else if line.starts_with("RESULT refit ") {
            let frame = num("ms").map(|x| x * 1e-3);
            match (kv.get("lib").copied(), kv.get("kind").copied()) {
                (Some("embree"), Some("refit")) => p.em_refit = frame,
                (Some("kdray"), Some("refit")) => p.kd_refit = frame,
                (Some("kdray"), Some("refit-wide")) => p.kd_refit_wide = frame,
                (Some("kdray"), Some("fast")) => p.kd_fast = frame,
                _ => {}
            }
        } else if line.starts_with("RESULT trace ") && is("mode", "packet") {
            p.kd_mrays_c = spread("kdray_mrays", "kdray_min", "kdray_max", 1.0);
            p.em_mrays = spread(
                "embree_high_mrays",
                "embree_high_min",
                "embree_high_max",
                1.0,
            );
            p.kd_cpu_c = num("kdray_cpu_mrays");
            p.em_cpu = num("embree_high_cpu_mrays");
        }
    }
    for p in points.iter() {
        if let Some(b) = p.kd_build_c {
            println!(
                "  {} tris: kdray build in the Embree bench (C API) {:.1} ms",
                p.tris,
                1e3 * b
            );
        }
    }
}

fn points_for_charts(points: &[Point]) -> charts::Data {
    let col = |f: &dyn Fn(&Point) -> Option<f64>| -> Vec<(f64, f64)> {
        points
            .iter()
            .filter_map(|p| f(p).map(|y| (p.tris as f64, y)))
            .collect()
    };
    charts::Data {
        kd_build: col(&|p| p.kd_build.map(|s| 1e3 * s.median)),
        em_build: col(&|p| p.em_build.map(|s| 1e3 * s.median)),
        kd_mrays: col(&|p| p.kd_mrays_c.or(p.kd_mrays).map(|s| s.median)),
        em_mrays: col(&|p| p.em_mrays.map(|s| s.median)),
        kd_cpu: col(&|p| p.kd_cpu_c),
        em_cpu: col(&|p| p.em_cpu),
        kd_bytes: col(&|p| Some(p.kd_bytes)),
        em_bytes: col(&|p| (p.em_bytes > 0.0).then_some(p.em_bytes)),
        kd_fast: col(&|p| p.kd_fast.map(|s| 1e3 * s)),
        kd_refit: col(&|p| p.kd_refit.map(|s| 1e3 * s)),
        kd_refit_wide: col(&|p| p.kd_refit_wide.map(|s| 1e3 * s)),
        em_refit: col(&|p| p.em_refit.map(|s| 1e3 * s)),
        em_medium: col(&|p| p.em_medium.map(|s| 1e3 * s)),
    }
}

#[path = "common/charts.rs"]
mod charts;
