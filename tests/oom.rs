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
use kdray::{BuildOptions, ErrorKind, Mesh, Ray, Scene};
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

#[test]
fn the_c_abi_reports_out_of_memory_and_changes_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let m = big_soup();
    let mut p = std::ptr::null_mut();
    // SAFETY: a valid out-pointer.
    assert_eq!(unsafe { kdr_scene_create(&mut p) }, KdrStatus::KDR_OK);
    let mut id = 0;
    let (v, i) = (m.vertices().as_flattened(), m.triangles().as_flattened());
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

fn sweep_options() -> BuildOptions {
    // One build thread: the same allocations in the same order in every run.
    BuildOptions {
        threads: 1,
        ..BuildOptions::default()
    }
}

/// A sweep's refusals, `KDRAY_OOM_SWEEP="first step count"`: allocation n of a rebuild for n =
/// first, first + step, ... below count.
fn sweep_spec(spec: &str) -> (usize, usize, usize) {
    let v: Vec<usize> = spec.split(' ').map(|x| x.parse().unwrap()).collect();
    assert!(v.len() == 3 && v[1] > 0, "KDRAY_OOM_SWEEP={spec:?}");
    (v[0], v[1], v[2])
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
    let (first, step, count) = sweep_spec(&spec);
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut s = sweep_scene();
    s.build(&sweep_options()).unwrap();
    let before = hits(&s);
    BACKTRACE.store(true, SeqCst);
    for n in (first..count).step_by(step) {
        let armed = arm(SWEEP_MIN, n);
        let r = s.build(&sweep_options());
        drop(armed);
        // The n-th allocation was there to refuse: the rebuild makes the allocations the parent
        // counted, in the same order.
        assert_eq!(
            FAILED.load(SeqCst),
            1,
            "SWEEP {n}: nothing refused (a rebuild made fewer than the {count} allocations counted)"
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
                println!("SWEEP {n}: out of memory ({e})");
            }
        }
    }
}

/// Refusals of a sweep by default: every `SAMPLE_STEP`-th allocation (0, 8, 16, ...: 97 of the
/// 769 at 6f28c2b, about 4 s). `KDRAY_OOM_STEP=1` refuses each one in turn, which `.ci/run` runs
/// as a step of its own (about 30 s on 2 cores).
const SAMPLE_STEP: usize = 8;

/// Refuses, in turn, each allocation of at least `SWEEP_MIN` bytes that a build makes (every
/// `KDRAY_OOM_STEP`-th, default [`SAMPLE_STEP`]), each in a rebuild of its own: each must end
/// with `OutOfMemory` and the scene as it was, never an abort. Debug builds also allocate for
/// their consistency checks (`kdtree::build::check_work`), which give up when refused: there the
/// build may succeed, with the same tree.
#[test]
fn every_allocation_of_a_build_may_fail() {
    let count = {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let mut s = sweep_scene();
        s.build(&sweep_options()).unwrap();
        let armed = arm(SWEEP_MIN, usize::MAX);
        s.build(&sweep_options()).unwrap();
        drop(armed);
        usize::MAX - FAIL_SKIP.load(SeqCst)
    };
    println!("a build makes {count} allocations of at least {SWEEP_MIN} bytes");
    // The scene's exact build makes 769 at 6f28c2b, the binned one (KDRAY_BUILD_QUALITY=fast, as
    // tests/all.sh runs the suite once) 32: far fewer would mean the sweep tests little.
    let least = match sweep_options().quality {
        kdray::scene::BuildQuality::High => 300,
        kdray::scene::BuildQuality::Fast => 20,
    };
    assert!(count > least, "only {count} allocations to refuse");
    let step: usize = std::env::var("KDRAY_OOM_STEP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SAMPLE_STEP)
        .max(1);
    let want: Vec<usize> = (0..count).step_by(step).collect();
    let mut seen = vec![None::<bool>; count];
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
            .env("KDRAY_OOM_SWEEP", format!("{} {step} {count}", want[next]))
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
        println!("SWEEP {n}: {}\n{}", out.status, &stderr[last..]);
        aborted.push(n);
        next += done + 1;
    }
    let built: Vec<usize> = want
        .iter()
        .copied()
        .filter(|&n| seen[n] == Some(false))
        .collect();
    println!(
        "refused {} of {count} allocations in turn: {} answered out of memory, {} built anyway \
         (debug checks), {} aborted",
        want.len(),
        want.iter().filter(|&&n| seen[n] == Some(true)).count(),
        built.len(),
        aborted.len()
    );
    assert!(
        aborted.is_empty(),
        "builds aborted or failed when allocation {aborted:?} was refused (see above)"
    );
    // Measured at 6f28c2b with debug assertions (the test profile): 397 of the 769 answer out
    // of memory, the other 372 are the debug checks'. Without them every refusal must.
    if !cfg!(debug_assertions) {
        assert!(
            built.is_empty(),
            "refusing allocations {built:?} did not fail the build"
        );
    }
    assert!(
        built.len() < want.len(),
        "no refusal failed the build: the sweep refused nothing the build needs"
    );
}
