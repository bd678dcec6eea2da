//! kd-tree build benchmark: build time (median of several builds) and memory per triangle on
//! Bunny, the other models of the scenes folder, hostile meshes (issue 16) and a ~1M-triangle
//! procedural scene, for both builds (HIGH and FAST), with the tree's figures and, as a signal
//! of tree quality, the time to trace 1024x1024 primary rays one by one through `intersect1`.
//!
//! `cargo bench --bench build` (scenes from `$KDRAY_SCENES`, default `../shared/scenes`).
//! Options: `KDRAY_BENCH_RUNS` builds per scene (default 7), `KDRAY_BENCH_THREADS` (default 0 =
//! all cores), `KDRAY_BENCH_ONLY` = `bunny`, `scenes` (the OBJ models), `hostile` or `large`,
//! `KDRAY_BENCH_QUALITY` = `high`, `fast` or `both` (default), `KDRAY_BENCH_NO_TRACE`;
//! `KDRAY_KI`, `KDRAY_EMPTY_BONUS`, `KDRAY_MAX_LEAF` override the cost model (for tuning).

#[path = "common/mod.rs"]
mod common;
use common::scenes::bumpy_torus;
use kdray::{BuildOptions, BuildQuality, Mesh, Ray, Scene};
use std::path::PathBuf;
use std::time::Instant;

fn env_u32(name: &str, default: u32) -> u32 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One 20,000-gon triangulated as an OBJ loader does: 19,998 slivers sharing a vertex.
fn polygon_fan(n: u32) -> Mesh {
    let v: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            [a.cos(), a.sin(), 0.0]
        })
        .collect();
    let idx: Vec<[u32; 3]> = (1..n - 1).map(|i| [0, i, i + 1]).collect();
    Mesh::new(&v, &idx).unwrap()
}

/// `n` long thin triangles in random directions, all within 1e-3 of the origin.
fn needles(n: usize) -> Mesh {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut v = Vec::new();
    for _ in 0..n {
        let c = [rnd() * 1e-3, rnd() * 1e-3, rnd() * 1e-3];
        let d = [rnd(), rnd(), rnd()];
        let w = [rnd(), rnd(), rnd()];
        v.push([0, 1, 2].map(|a| c[a] - d[a]));
        v.push([0, 1, 2].map(|a| c[a] + d[a]));
        v.push([0, 1, 2].map(|a| c[a] + d[a] + 0.01 * w[a]));
    }
    let idx: Vec<[u32; 3]> = (0..n as u32)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    Mesh::new(&v, &idx).unwrap()
}

/// `bench_scene` for each quality `KDRAY_BENCH_QUALITY` asks for.
fn bench_qualities(name: &str, meshes: Vec<Mesh>, runs: u32, threads: u32) {
    let q = std::env::var("KDRAY_BENCH_QUALITY").unwrap_or_default();
    for quality in [BuildQuality::High, BuildQuality::Fast] {
        if q.eq_ignore_ascii_case(if quality == BuildQuality::High {
            "fast"
        } else {
            "high"
        }) {
            continue;
        }
        bench_scene(name, meshes.clone(), runs, threads, quality);
    }
}

fn bench_scene(name: &str, meshes: Vec<Mesh>, runs: u32, threads: u32, quality: BuildQuality) {
    let mut scene = Scene::new();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for m in meshes {
        for p in m.vertices().unwrap() {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        scene.add_mesh(m).unwrap();
    }
    let mut opts = BuildOptions {
        threads,
        quality,
        ..Default::default()
    };
    // Cost-model overrides, for tuning.
    let env_f32 = |n: &str| std::env::var(n).ok().and_then(|s| s.parse::<f32>().ok());
    if let Some(x) = env_f32("KDRAY_KI") {
        opts.kd.intersection_cost = x;
    }
    if let Some(x) = env_f32("KDRAY_EMPTY_BONUS") {
        opts.kd.empty_bonus = x;
    }
    if let Some(x) = env_f32("KDRAY_MAX_LEAF") {
        opts.kd.max_leaf_size = x as u32;
    }
    let mut times = Vec::new();
    for _ in 0..runs {
        let t = Instant::now();
        scene.build(&opts).unwrap();
        times.push(t.elapsed().as_secs_f64());
    }
    let info = scene.info().unwrap();
    let tris = info.triangles as f64;
    println!(
        "== {name}: {} triangles, {} build",
        info.triangles,
        quality.name()
    );
    println!(
        "build: median {:.1} ms over {runs} runs (min {:.1}, max {:.1})",
        1e3 * median(times.clone()),
        1e3 * times.iter().cloned().fold(f64::INFINITY, f64::min),
        1e3 * times.iter().cloned().fold(0.0, f64::max)
    );
    println!(
        "tree: nodes {} leaves {} references {} ({:.2}/tri) max_depth {} sah_cost {:.2}",
        info.nodes,
        info.leaves,
        info.references,
        info.references as f64 / tris,
        info.max_depth,
        info.sah_cost
    );
    println!(
        "bytes/tri: total {:.1} (triangles {:.1}, nodes {:.1}, references {:.1}, meshes+rest {:.1})",
        info.bytes_total as f64 / tris,
        info.bytes_triangles as f64 / tris,
        info.bytes_nodes as f64 / tris,
        info.bytes_references as f64 / tris,
        (info.bytes_total - info.bytes_triangles - info.bytes_nodes - info.bytes_references) as f64
            / tris
    );

    if std::env::var_os("KDRAY_BENCH_NO_TRACE").is_some() {
        return;
    }
    // Primary rays from a point in front of the box, through a 1024x1024 image plane that frames it.
    let c = [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        0.5 * (lo[2] + hi[2]),
    ];
    let ext = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let eye = [c[0], c[1], c[2] + 2.0 * ext];
    let res = 1024;
    let t = Instant::now();
    let mut hits = 0u64;
    for y in 0..res {
        for x in 0..res {
            let px = c[0] + ext * ((x as f32 + 0.5) / res as f32 - 0.5);
            let py = c[1] + ext * (0.5 - (y as f32 + 0.5) / res as f32);
            let d = [px - eye[0], py - eye[1], c[2] - eye[2]];
            let h = scene.intersect1(&Ray::new(eye, d), 0).unwrap();
            hits += h.is_hit() as u64;
        }
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "trace: {res}x{res} primary rays, single-ray intersect1, one thread: {:.0} ms ({:.2} Mrays/s, {:.1}% hit)",
        1e3 * s,
        (res * res) as f64 / s / 1e6,
        100.0 * hits as f64 / (res * res) as f64
    );
}

fn main() {
    let runs = env_u32("KDRAY_BENCH_RUNS", 7).max(1);
    let threads = env_u32("KDRAY_BENCH_THREADS", 0);
    // "bunny" or "large" runs only that scene.
    let only = std::env::var("KDRAY_BENCH_ONLY").unwrap_or_default();
    let dir = std::env::var_os("KDRAY_SCENES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes"));
    let models: &[&str] = match only.as_str() {
        "" | "scenes" => &["bunny.obj", "sponza_column.obj", "teapot.obj", "cow.obj"],
        "bunny" => &["bunny.obj"],
        _ => &[],
    };
    for m in models {
        let path = dir.join(m);
        if path.is_file() {
            let mut s = Scene::new();
            s.add_obj(&path).unwrap();
            bench_qualities(m, s.meshes().to_vec(), runs, threads);
        } else {
            println!(
                "skipped: scene {} not found (set KDRAY_SCENES)",
                path.display()
            );
        }
    }
    if only.is_empty() || only == "hostile" {
        bench_qualities(
            "polygon fan (one 20,000-gon)",
            vec![polygon_fan(20_000)],
            runs,
            threads,
        );
        bench_qualities(
            "20,000 needles through one point",
            vec![needles(20_000)],
            runs,
            threads,
        );
    }
    if only.is_empty() || only == "large" {
        // 708 * 706 * 2 = 999,696 triangles.
        let torus = bumpy_torus(708, 706);
        bench_qualities(
            "bumpy torus (procedural)",
            vec![torus],
            runs.min(3),
            threads,
        );
    }
}
