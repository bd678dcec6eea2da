//! Resource limits: a build that cannot allocate reports `OutOfMemory` (`KDR_ERROR_OUT_OF_MEMORY`
//! in C) and leaves the scene as it was, instead of aborting the host process; and `bytes_total`
//! is what the scene really holds. A counting global allocator, which can be told to fail,
//! stands in for a machine without the memory.
//!
//! The allocator is process-wide and the build runs on threads of its own, so the tests take a
//! lock and each one arms the failure only around the call it tests.

mod common;
use common::*;
use kdray::ffi::*;
use kdray::{BuildOptions, BuildQuality, ErrorKind, Mesh, Ray, Scene, StructureSet};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicIsize, AtomicUsize, Ordering::SeqCst};

/// Counts live bytes; while armed, fails the first allocation of at least `FAIL_MIN` bytes after
/// `FAIL_SKIP` such allocations have succeeded.
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);
static FAIL_MIN: AtomicUsize = AtomicUsize::new(usize::MAX);
static FAIL_SKIP: AtomicUsize = AtomicUsize::new(0);
static FAILED: AtomicUsize = AtomicUsize::new(0);

static BACKTRACE: AtomicBool = AtomicBool::new(false);

/// While set, the sizes of the allocations an arming lets pass go to `SIZES`, in order (the
/// first `SIZES.len()` of them; `RECORDED` counts them all). Atomics: the allocator cannot
/// allocate to record.
static RECORD: AtomicBool = AtomicBool::new(false);
static RECORDED: AtomicUsize = AtomicUsize::new(0);
static SIZES: [AtomicUsize; 4096] = [const { AtomicUsize::new(0) }; 4096];

thread_local! {
    /// Set while this thread prints a backtrace, whose own allocations must not fail.
    static IN_HOOK: Cell<bool> = const { Cell::new(false) };
}

/// Where the refused allocation came from, for the report of a sweep that aborted.
fn print_backtrace(size: usize) {
    if IN_HOOK.with(|h| h.replace(true)) {
        return;
    }
    eprintln!(
        "refused {size} bytes at:\n{}",
        std::backtrace::Backtrace::force_capture()
    );
    IN_HOOK.with(|h| h.set(false));
}

impl Counting {
    fn refuse(size: usize) -> bool {
        if size < FAIL_MIN.load(SeqCst) || IN_HOOK.with(|h| h.get()) {
            return false;
        }
        let skip = FAIL_SKIP
            .fetch_update(SeqCst, SeqCst, |s| s.checked_sub(1))
            .is_ok();
        if skip && RECORD.load(SeqCst) {
            let i = RECORDED.fetch_add(1, SeqCst);
            if let Some(at) = SIZES.get(i) {
                at.store(size, SeqCst);
            }
        }
        if !skip {
            // One refusal per arming: every allocation site must cope with its own failure,
            // and what runs after it (unwinding, messages) can still allocate.
            FAIL_MIN.store(usize::MAX, SeqCst);
            FAILED.fetch_add(1, SeqCst);
            if BACKTRACE.load(SeqCst) {
                print_backtrace(size);
            }
        }
        !skip
    }
}

// SAFETY: forwards to `System`, only ever failing (returning null) where `GlobalAlloc` allows it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if Self::refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's contract, passed on.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            LIVE.fetch_add(layout.size() as isize, SeqCst);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if Self::refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's contract, passed on.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            LIVE.fetch_add(layout.size() as isize, SeqCst);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, SeqCst);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() && Self::refuse(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's contract, passed on.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_add(new_size as isize - layout.size() as isize, SeqCst);
        }
        p
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

static SERIAL: Mutex<()> = Mutex::new(());

/// Fails one allocation of at least `min` bytes after `skip` of them succeeded, unless dropped first.
struct Armed;

fn arm(min: usize, skip: usize) -> Armed {
    FAILED.store(0, SeqCst);
    FAIL_SKIP.store(skip, SeqCst);
    FAIL_MIN.store(min, SeqCst);
    Armed
}

impl Drop for Armed {
    fn drop(&mut self) {
        FAIL_MIN.store(usize::MAX, SeqCst);
    }
}

/// The sizes of the allocations of at least `min` bytes that `build` makes, in order. Deterministic
/// only with one build thread.
fn allocations(min: usize, build: impl FnOnce()) -> Vec<usize> {
    RECORDED.store(0, SeqCst);
    RECORD.store(true, SeqCst);
    let armed = arm(min, usize::MAX);
    build();
    drop(armed);
    RECORD.store(false, SeqCst);
    let n = RECORDED.load(SeqCst);
    assert_eq!(n, usize::MAX - FAIL_SKIP.load(SeqCst));
    assert!(n <= SIZES.len(), "{n} allocations, more than SIZES holds");
    SIZES[..n].iter().map(|a| a.load(SeqCst)).collect()
}

const N: usize = 20_000;

fn big_soup() -> Mesh {
    soup(N, 0.05, &mut Rng::new(5))
}

fn probe_rays() -> Vec<Ray> {
    camera_rays([-1.0; 3], [1.0; 3], 24)
}

fn hits(s: &Scene) -> Vec<(u32, u32, u32)> {
    probe_rays()
        .iter()
        .map(|r| {
            let h = s.intersect1(r, 0).unwrap();
            (h.geom_id, h.prim_id, h.t.to_bits())
        })
        .collect()
}

/// Allocations this large (and larger) are only the build's per-triangle arrays: the TriAccel
/// records (48 bytes each) and the clipped corners (36 bytes each). The kd-tree build's own
/// arrays of this scene stay below it.
const PER_TRIANGLE_ARRAYS: usize = 30 * N;

#[test]
fn a_build_that_cannot_allocate_reports_out_of_memory_and_changes_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut s = Scene::new();
    s.add_mesh(big_soup()).unwrap();

    // Unbuilt before: still unbuilt after, whichever of the large arrays could not be had.
    for skip in 0..2 {
        let armed = arm(PER_TRIANGLE_ARRAYS, skip);
        let e = s.build(&BuildOptions::default()).unwrap_err();
        drop(armed);
        assert_eq!(
            FAILED.load(SeqCst),
            1,
            "skip {skip}: one allocation refused"
        );
        assert_eq!(e.kind(), ErrorKind::OutOfMemory, "skip {skip}: {e}");
        assert!(e.message().contains("out of memory"), "{e}");
        assert!(!s.is_built());
        assert_eq!(s.meshes().len(), 1);
    }

    // Built before: the old acceleration structure stays, with the same hits and figures.
    s.build(&BuildOptions::default()).unwrap();
    let (before, info) = (hits(&s), s.info().unwrap());
    for skip in 0..2 {
        let armed = arm(PER_TRIANGLE_ARRAYS, skip);
        let e = s.build(&BuildOptions::default()).unwrap_err();
        drop(armed);
        assert_eq!(e.kind(), ErrorKind::OutOfMemory, "skip {skip}: {e}");
        assert!(s.is_built());
        assert_eq!(hits(&s), before);
        let after = s.info().unwrap();
        assert_eq!(
            (after.nodes, after.references, after.bytes_total),
            (info.nodes, info.references, info.bytes_total)
        );
    }
}

/// Triangles of the scene of `a_wide_bvh_build_that_cannot_allocate_changes_nothing`: enough
/// for the wide build to build subtrees in parallel two levels down (from 4096 triangles).
const WIDE_N: usize = 10_000;

/// Allocations this large (and larger) of the build with the wide BVH of that scene, past the
/// kd-tree build's: the wide build's arrays (the triangles' boxes, 28 bytes each; the binary
/// nodes, 72 per triangle, which the subtrees built in parallel fill in place; the leaf order;
/// the wide nodes), the record order and the records put in it.
const WIDE_ARRAYS: usize = 4 * WIDE_N;

/// A refused allocation anywhere in the wide BVH's build (of a scene large enough for subtrees
/// built in parallel, unlike `every_allocation_of_a_build_may_fail`'s) answers `OutOfMemory`
/// and leaves the scene as it was.
#[test]
fn a_wide_bvh_build_that_cannot_allocate_changes_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // One build thread: the k-th large allocation is the same one in every rebuild.
    let wide = BuildOptions {
        threads: 1,
        structures: StructureSet::BOTH,
        ..BuildOptions::default()
    };
    let kd = BuildOptions {
        structures: StructureSet::KD_TREE,
        ..wide
    };
    let mut s = Scene::new();
    s.add_mesh(soup(WIDE_N, 0.05, &mut Rng::new(6))).unwrap();
    s.build(&wide).unwrap();
    let alone = allocations(WIDE_ARRAYS, || s.build(&kd).unwrap());
    let sizes = allocations(WIDE_ARRAYS, || s.build(&wide).unwrap());
    // With one build thread the kd-tree is built first, with the same allocations as alone.
    let shared = alone.iter().zip(&sizes).take_while(|(a, b)| a == b).count();
    let refuse = shared..sizes.len();
    println!("refusing allocations {refuse:?} of at least {WIDE_ARRAYS} bytes: {sizes:?}");
    // At least the boxes, the binary nodes, the leaf order, the wide nodes, the record order and
    // the records.
    assert!(refuse.len() >= 6, "{refuse:?} of {sizes:?}");
    // Built before with the kd-tree alone and with the wide BVH: each stays as it was.
    for before in [kd, wide] {
        s.build(&before).unwrap();
        let (hits_before, info) = (hits(&s), s.info().unwrap());
        for skip in refuse.clone() {
            let armed = arm(WIDE_ARRAYS, skip);
            let e = s.build(&wide).unwrap_err();
            drop(armed);
            assert_eq!(
                FAILED.load(SeqCst),
                1,
                "skip {skip}: one allocation refused"
            );
            assert_eq!(e.kind(), ErrorKind::OutOfMemory, "skip {skip}: {e}");
            assert!(s.is_built());
            assert_eq!(hits(&s), hits_before, "skip {skip}");
            let after = s.info().unwrap();
            assert_eq!(
                (after.nodes, after.bytes_total, after.structures),
                (info.nodes, info.bytes_total, before.structures),
                "skip {skip}"
            );
        }
    }
}

/// A refused allocation anywhere in a refit ([`BuildQuality::Refit`]) answers `OutOfMemory`
/// and leaves the scene unbuilt, as the move left it, with the build before kept: the next
/// refit refits it, to the hits of a twin scene whose refits all succeeded.
#[test]
fn a_refit_that_cannot_allocate_keeps_the_build_to_refit() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let opts = BuildOptions {
        threads: 1,
        structures: StructureSet::BOTH,
        ..BuildOptions::default()
    };
    let refit = BuildOptions {
        quality: BuildQuality::Refit,
        ..opts
    };
    let mesh = soup(WIDE_N, 0.05, &mut Rng::new(7));
    let moved = |f: u32| -> Vec<[f32; 3]> {
        let d = 0.01 * f as f32;
        mesh.vertices()
            .unwrap()
            .iter()
            .map(|p| [p[0] + d * p[1].sin(), p[1], p[2] + d])
            .collect()
    };
    let (mut s, mut twin) = (Scene::new(), Scene::new());
    for x in [&mut s, &mut twin] {
        x.add_mesh(mesh.clone()).unwrap();
        x.build(&opts).unwrap();
        x.update_vertices(0, &moved(1)).unwrap();
    }
    twin.build(&refit).unwrap();
    let sizes = allocations(WIDE_ARRAYS, || s.build(&refit).unwrap());
    assert_eq!(s.info().unwrap().quality, BuildQuality::Refit);
    println!("a refit's allocations of at least {WIDE_ARRAYS} bytes: {sizes:?}");
    // The corners, and the kd-tree's arrays.
    assert!(sizes.len() >= 3, "{sizes:?}");
    for skip in 0..sizes.len() {
        let f = skip as u32 + 2;
        s.update_vertices(0, &moved(f)).unwrap();
        let armed = arm(WIDE_ARRAYS, skip);
        let e = s.build(&refit).unwrap_err();
        drop(armed);
        assert_eq!(
            FAILED.load(SeqCst),
            1,
            "skip {skip}: one allocation refused"
        );
        assert_eq!(e.kind(), ErrorKind::OutOfMemory, "skip {skip}: {e}");
        assert!(!s.is_built());
        s.build(&refit).unwrap();
        assert_eq!(
            s.info().unwrap().quality,
            BuildQuality::Refit,
            "skip {skip}"
        );
        twin.update_vertices(0, &moved(f)).unwrap();
        twin.build(&refit).unwrap();
        assert_eq!(hits(&s), hits(&twin), "skip {skip}");
        assert_eq!(s.tie_order().unwrap(), twin.tie_order().unwrap());
    }
}

/// A refit of the wide BVH alone reuses the build before's records and nodes in place: it makes
/// no allocation of 1 KiB or more (issue 32: rebuilds after a vertex update allocate nothing the
/// first build did not), so an animation refit every frame does not touch the allocator.
#[test]
fn a_refit_of_the_wide_bvh_alone_allocates_nothing_large() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let opts = BuildOptions {
        threads: 1,
        structures: StructureSet::WIDE_BVH,
        ..BuildOptions::default()
    };
    let refit = BuildOptions {
        quality: BuildQuality::Refit,
        ..opts
    };
    let mesh = soup(WIDE_N, 0.05, &mut Rng::new(8));
    let moved: Vec<[f32; 3]> = mesh
        .vertices()
        .unwrap()
        .iter()
        .map(|p| [p[0] + 0.01 * p[1].sin(), p[1], p[2]])
        .collect();
    let mut s = Scene::new();
    s.add_mesh(mesh).unwrap();
    s.build(&opts).unwrap();
    s.update_vertices(0, &moved).unwrap();
    let sizes = allocations(SWEEP_MIN, || s.build(&refit).unwrap());
    assert_eq!(s.info().unwrap().quality, BuildQuality::Refit);
    assert!(sizes.is_empty(), "a refit allocated {sizes:?}");
}

#[test]
fn the_c_abi_reports_out_of_memory_and_changes_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let m = big_soup();
    let mut p = std::ptr::null_mut();
    // SAFETY: a valid out-pointer.
    assert_eq!(unsafe { kdr_scene_create(&mut p) }, KdrStatus::KDR_OK);
    let mut id = 0;
    let (v, i) = (
        m.vertices().unwrap().as_flattened(),
        m.triangles().unwrap().as_flattened(),
    );
    // SAFETY: live scene; `v` holds vertex_count packed xyz, `i` whole triangles.
    let st = unsafe {
        kdr_scene_add_triangles(
            p,
            v.as_ptr(),
            m.vertex_count(),
            12,
            i.as_ptr(),
            m.triangle_count(),
            &mut id,
        )
    };
    assert_eq!(st, KdrStatus::KDR_OK);
    // SAFETY: live scene, NULL options.
    assert_eq!(
        unsafe { kdr_scene_build(p, std::ptr::null()) },
        KdrStatus::KDR_OK
    );
    let mut info = KdrSceneInfo::default();
    // SAFETY: live scene, valid out-pointer.
    assert_eq!(
        unsafe { kdr_scene_get_info(p, &mut info) },
        KdrStatus::KDR_OK
    );

    let armed = arm(PER_TRIANGLE_ARRAYS, 0);
    // SAFETY: live scene, NULL options.
    let st = unsafe { kdr_scene_build(p, std::ptr::null()) };
    drop(armed);
    // SAFETY: never NULL, NUL-terminated.
    let msg = unsafe { std::ffi::CStr::from_ptr(kdr_last_error_message()) }
        .to_string_lossy()
        .into_owned();
    assert_eq!(st, KdrStatus::KDR_ERROR_OUT_OF_MEMORY, "{msg}");
    assert!(
        msg.starts_with("kdr_scene_build: out of memory while allocating "),
        "{msg}"
    );
    // Still built, as before.
    let mut again = KdrSceneInfo::default();
    // SAFETY: live scene, valid out-pointer.
    assert_eq!(
        unsafe { kdr_scene_get_info(p, &mut again) },
        KdrStatus::KDR_OK
    );
    assert_eq!(
        (again.nodes, again.bytes_total),
        (info.nodes, info.bytes_total)
    );

    // Adding a mesh copies it: a copy that cannot be had is refused too, and the scene is unchanged.
    let armed = arm(v.len() * 4 / 2, 0);
    // SAFETY: as above.
    let st = unsafe {
        kdr_scene_add_triangles(
            p,
            v.as_ptr(),
            m.vertex_count(),
            12,
            i.as_ptr(),
            m.triangle_count(),
            &mut id,
        )
    };
    drop(armed);
    assert_eq!(st, KdrStatus::KDR_ERROR_OUT_OF_MEMORY);
    // SAFETY: live scene, valid out-pointer.
    assert_eq!(
        unsafe { kdr_scene_get_info(p, &mut again) },
        KdrStatus::KDR_OK
    );
    assert_eq!(again.triangles, N as u64, "no half-added mesh; still built");
    // SAFETY: created above, destroyed once.
    unsafe { kdr_scene_destroy(p) };
}

#[test]
fn bytes_total_is_what_the_allocator_saw() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Rayon's global pool (created once, on the first build) is not the scene's memory.
    common::build(vec![grid(2, 2, 0.0, 1.0)]);
    type Make = fn() -> Vec<Mesh>;
    let scenes: [(&str, Make); 2] = [
        ("soup", || vec![big_soup()]),
        ("sphere + grid", || {
            vec![uv_sphere(60, [0.0; 3], 1.0), grid(50, 0, 0.5, 2.0)]
        }),
    ];
    // Each intersector stores its own records.
    for (name, make) in scenes {
        for k in kdray::Intersector::ALL {
            // The meshes move into the scene: their memory is the scene's.
            let before = LIVE.load(SeqCst);
            let meshes = make();
            let mut s = Scene::new();
            for m in meshes {
                s.add_mesh(m).unwrap();
            }
            let o = BuildOptions {
                intersector: k,
                ..BuildOptions::default()
            };
            s.build(&o).unwrap();
            let held = (LIVE.load(SeqCst) - before) as f64;
            let reported = s.info().unwrap().bytes_total as f64;
            let err = (reported - held).abs() / held;
            println!("{name} {k:?}: allocator {held} bytes, bytes_total {reported} ({err:.4})");
            assert!(
                err <= 0.05,
                "{name} {k:?}: bytes_total {reported} but the scene holds {held} bytes"
            );
            drop(s);
        }
    }
}

/// Allocations a sweep may refuse: every one of a build's but the smallest (messages, thread
/// handles), which a process that is that short of memory cannot survive anyway.
const SWEEP_MIN: usize = 1024;

fn sweep_scene() -> Scene {
    let mut s = Scene::new();
    s.add_mesh(soup(3000, 0.1, &mut Rng::new(9))).unwrap();
    s.add_mesh(uv_sphere(12, [0.0; 3], 0.7)).unwrap();
    s
}

/// The build a sweep refuses allocations of: the kd-tree alone, with the wide BVH beside it (the
/// default), or the wide BVH alone. One build thread: the same allocations in the same order in
/// every run.
fn sweep_options(set: StructureSet) -> BuildOptions {
    BuildOptions {
        threads: 1,
        structures: set,
        ..BuildOptions::default()
    }
}

const SETS: [StructureSet; 3] = [
    StructureSet::KD_TREE,
    StructureSet::BOTH,
    StructureSet::WIDE_BVH,
];

fn structures(set: StructureSet) -> &'static str {
    match (set.kd_tree, set.wide_bvh) {
        (true, false) => "kd",
        (true, true) => "kd+wide",
        _ => "wide",
    }
}

/// A sweep's refusals, `KDRAY_OOM_SWEEP="structures first step end"`: allocation n of a rebuild
/// with `structures` ([`structures`]) for n = first, first + step, ... below end.
fn sweep_spec(spec: &str) -> (StructureSet, usize, usize, usize) {
    let v: Vec<&str> = spec.split(' ').collect();
    assert!(v.len() == 4, "KDRAY_OOM_SWEEP={spec:?}");
    let wide = SETS
        .into_iter()
        .find(|&w| structures(w) == v[0])
        .unwrap_or_else(|| panic!("KDRAY_OOM_SWEEP={spec:?}"));
    let n: Vec<usize> = v[1..].iter().map(|x| x.parse().unwrap()).collect();
    assert!(n[1] > 0, "KDRAY_OOM_SWEEP={spec:?}");
    (wide, n[0], n[1], n[2])
}

/// What a failed build must leave as it was, besides the hits.
fn figures(s: &Scene) -> (u64, u64, u64, StructureSet) {
    let i = s.info().unwrap();
    (i.nodes, i.references, i.bytes_total, i.structures)
}

/// Run by `every_allocation_of_a_build_may_fail` in a child process (this test binary again,
/// with `--ignored`; ignored in a normal run, where it would have nothing to do): rebuilds the
/// scene once per allocation named by `KDRAY_OOM_SWEEP` ([`sweep_spec`]), refusing that one,
/// and prints a `SWEEP n:` line per refusal. An abort there kills only the child; the parent
/// starts another child after the allocation that aborted.
#[test]
#[ignore = "the child of every_allocation_of_a_build_may_fail, which runs it with KDRAY_OOM_SWEEP"]
fn sweep_child() {
    let spec = std::env::var("KDRAY_OOM_SWEEP").expect(
        "sweep_child is every_allocation_of_a_build_may_fail's child: KDRAY_OOM_SWEEP unset",
    );
    let (wide, first, step, end) = sweep_spec(&spec);
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut s = sweep_scene();
    s.build(&sweep_options(wide)).unwrap();
    let (before, held) = (hits(&s), figures(&s));
    assert_eq!(held.3, wide);
    BACKTRACE.store(true, SeqCst);
    for n in (first..end).step_by(step) {
        let armed = arm(SWEEP_MIN, n);
        let r = s.build(&sweep_options(wide));
        drop(armed);
        // The n-th allocation was there to refuse: the rebuild makes the allocations the parent
        // counted, in the same order.
        assert_eq!(
            FAILED.load(SeqCst),
            1,
            "SWEEP {n}: nothing refused (a rebuild made fewer than the {end} allocations counted)"
        );
        match r {
            Ok(()) => {
                assert_eq!(hits(&s), before, "a rebuild changed the hits");
                println!("SWEEP {n}: built");
            }
            Err(e) => {
                assert_eq!(e.kind(), ErrorKind::OutOfMemory, "{e}");
                assert!(s.is_built());
                assert_eq!(hits(&s), before, "a failed build changed the scene");
                assert_eq!(figures(&s), held, "a failed build changed the scene");
                println!("SWEEP {n}: out of memory ({e})");
            }
        }
    }
}

/// Refusals of a sweep by default: every `SAMPLE_STEP`-th allocation (0, 8, 16, ...).
/// `KDRAY_OOM_STEP=1` refuses each one of the default build in turn, which `.ci/run` runs as a
/// step of its own (the README gives its time).
const SAMPLE_STEP: usize = 8;

/// What the refusals of a sweep ended in: how many were refused and how many answered out of
/// memory; the allocations after whose refusal the build succeeded anyway, and those whose
/// refusal killed the child.
struct Tally {
    refused: usize,
    answered: usize,
    built: Vec<usize>,
    aborted: Vec<usize>,
}

/// Refuses allocations `first, first + step, ...` below `end` of a rebuild with the structures
/// `wide`, each in a rebuild of its own, in child processes ([`sweep_child`]).
fn sweep(wide: StructureSet, first: usize, step: usize, end: usize) -> Tally {
    let started = std::time::Instant::now();
    let want: Vec<usize> = (first..end).step_by(step).collect();
    let mut seen = vec![None::<bool>; end];
    let mut aborted = Vec::new();
    let mut next = 0;
    while next < want.len() {
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--ignored",
                "--exact",
                "sweep_child",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(
                "KDRAY_OOM_SWEEP",
                format!("{} {} {step} {end}", structures(wide), want[next]),
            )
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        for line in stdout.lines() {
            // libtest prints "test sweep_child ... " before the child's first line.
            let Some(at) = line.find("SWEEP ") else {
                continue;
            };
            let rest = &line[at + 6..];
            let (n, what) = rest.split_once(": ").unwrap();
            seen[n.parse::<usize>().unwrap()] = Some(what.starts_with("out of memory"));
        }
        let done = want[next..]
            .iter()
            .take_while(|&&n| seen[n].is_some())
            .count();
        if out.status.success() {
            assert!(stdout.contains("1 passed"), "child: {stdout}");
            assert_eq!(
                next + done,
                want.len(),
                "the child skipped refusals: {stdout}"
            );
            break;
        }
        // The child died at the first refusal it did not report: its last backtrace is that
        // refusal's (or its panic message follows it).
        let n = want[next + done];
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.rfind("refused ").unwrap_or(0);
        println!(
            "SWEEP {} {n}: {}\n{}",
            structures(wide),
            out.status,
            &stderr[last..]
        );
        aborted.push(n);
        next += done + 1;
    }
    let t = Tally {
        refused: want.len(),
        answered: want.iter().filter(|&&n| seen[n] == Some(true)).count(),
        built: want
            .iter()
            .copied()
            .filter(|&n| seen[n] == Some(false))
            .collect(),
        aborted,
    };
    println!(
        "{}: refused {} of allocations {first}..{end} (every {step}): {} answered out of \
         memory, {} built anyway (debug checks), {} aborted; {:.1} s",
        structures(wide),
        t.refused,
        t.answered,
        t.built.len(),
        t.aborted.len(),
        started.elapsed().as_secs_f64()
    );
    assert!(
        t.aborted.is_empty(),
        "{}: builds aborted or failed when allocation {:?} was refused (see above)",
        structures(wide),
        t.aborted
    );
    // Measured at a5aeeec with debug assertions (the test profile): 431 of the kd-tree's 844
    // answer out of memory, the other 413 are the debug checks'. Without them every refusal
    // must.
    if !cfg!(debug_assertions) {
        assert!(
            t.built.is_empty(),
            "{}: refusing allocations {:?} did not fail the build",
            structures(wide),
            t.built
        );
    }
    assert!(
        t.built.len() < t.refused,
        "{}: no refusal failed the build: the sweep refused nothing the build needs",
        structures(wide)
    );
    t
}

/// Refuses, in turn, each allocation of at least `SWEEP_MIN` bytes that a build makes (every
/// `KDRAY_OOM_STEP`-th, default [`SAMPLE_STEP`]), each in a rebuild of its own: each must end
/// with `OutOfMemory` and the scene as it was, never an abort. Every choice of structures: the
/// kd-tree alone, with the wide BVH (the default), and the wide BVH alone. Debug builds also allocate for their consistency checks
/// (`kdtree::build::check_work`), which give up when refused: there the build may succeed, with
/// the same tree.
#[test]
fn every_allocation_of_a_build_may_fail() {
    // Held throughout, the sweep included: reading the children's output allocates in this
    // process, which the tests that count the allocator's live bytes would see.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let counted = |wide: StructureSet| {
        let mut s = sweep_scene();
        s.build(&sweep_options(wide)).unwrap();
        allocations(SWEEP_MIN, || s.build(&sweep_options(wide)).unwrap())
    };
    let (kd, wide, alone) = (
        counted(StructureSet::KD_TREE),
        counted(StructureSet::BOTH),
        counted(StructureSet::WIDE_BVH),
    );
    // With one build thread the kd-tree is built before the wide BVH, with the same allocations
    // as alone: those the two builds share.
    let shared = kd.iter().zip(&wide).take_while(|(a, b)| a == b).count();
    println!(
        "a build makes {} allocations of at least {SWEEP_MIN} bytes with the kd-tree alone, {} \
         with the wide BVH, the first {shared} of them the same",
        kd.len(),
        wide.len()
    );
    // The scene's exact kd build makes 844 at a5aeeec, the binned one (KDRAY_BUILD_QUALITY=fast,
    // as tests/all.sh runs the suite once) 32: far fewer would mean the sweep tests little.
    let least = match BuildOptions::default().quality {
        BuildQuality::High => 300,
        BuildQuality::Fast | BuildQuality::Refit => 20,
    };
    assert!(kd.len() > least, "only {} allocations to refuse", kd.len());
    // Its own arrays (the triangles' boxes, the binary nodes, the leaf order, the wide nodes),
    // the record order and the records put in it.
    assert!(
        wide.len() >= shared + 6,
        "only {} allocations past the kd-tree's with the wide BVH",
        wide.len() - shared
    );
    let step: usize = std::env::var("KDRAY_OOM_STEP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SAMPLE_STEP)
        .max(1);
    let t = [
        // The default build, both structures: every step-th allocation, the kd-tree's first.
        sweep(StructureSet::BOTH, 0, step, shared),
        // The wide BVH's own, few: every one, whatever the step.
        sweep(StructureSet::BOTH, shared, 1, wide.len()),
        // The kd-tree alone: the same sites as the default's first ones, refused again only to
        // see that nothing else is held then; a sample.
        sweep(StructureSet::KD_TREE, 0, step * SAMPLE_STEP, kd.len()),
        // The wide BVH alone, as few as its own: every one.
        sweep(StructureSet::WIDE_BVH, 0, 1, alone.len()),
    ];
    println!(
        "refused {} allocations in all: {} answered out of memory, {} built anyway",
        t.iter().map(|t| t.refused).sum::<usize>(),
        t.iter().map(|t| t.answered).sum::<usize>(),
        t.iter().map(|t| t.built.len()).sum::<usize>()
    );
}
