//! The sample renderer (examples/render.cpp) as a user runs it: compiled with the host's C++
//! compiler against the static library, run on the built-in scene, its PNG decoded and checked.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// The renderer's background colour (sRGB), written where a primary ray misses.
const BACKGROUND: [u8; 3] = [97, 135, 174];

/// `rustc -vV`'s host triple: tests get none of the build-script variables (`TARGET`, `HOST`)
/// that `cc` normally reads, so the target is given explicitly.
fn host_triple() -> String {
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let out = Command::new(rustc)
        .arg("-vV")
        .output()
        .expect("run rustc -vV");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("rustc -vV reports the host")
        .trim()
        .to_string()
}

/// The static library cargo built for this test run. Cargo compiles the library once per profile
/// with all its crate types (rlib, staticlib, cdylib) and, for `cargo test`, leaves them in
/// `deps/` beside the test executable without copying them up a level; `cargo build` copies them
/// up. Both places are tried; if neither has it (another build tool), a nested `cargo build --lib`
/// into a separate target directory makes one, so that it cannot race this cargo's own lock.
fn static_library() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps directory");
    for dir in [Some(deps), deps.parent()].into_iter().flatten() {
        let lib = dir.join("libkdray.a");
        if lib.is_file() {
            return lib;
        }
    }
    let target = Path::new(env!("CARGO_TARGET_TMPDIR")).join("nested-target");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--lib", "--release", "--manifest-path"])
        .arg(Path::new(ROOT).join("Cargo.toml"))
        .arg("--target-dir")
        .arg(&target)
        .status()
        .expect("run nested cargo build");
    assert!(status.success(), "nested cargo build --lib failed");
    target.join("release").join("libkdray.a")
}

/// Compiles examples/render.cpp once per test process; compiler warnings fail the test, as the
/// renderer is meant to build warnings-clean with -Wall -Wextra.
fn renderer() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let host = host_triple();
        let compiler = cc::Build::new()
            .cpp(true)
            .target(&host)
            .host(&host)
            .opt_level(2)
            .debug(false)
            .cargo_metadata(false)
            .cargo_warnings(false)
            .get_compiler();
        let bin = Path::new(env!("CARGO_TARGET_TMPDIR")).join("kdray-render");
        let mut cmd = compiler.to_command();
        cmd.args(["-std=c++17", "-Wall", "-Wextra"])
            .arg(Path::new(ROOT).join("examples/render.cpp"))
            .arg(format!("-I{}", Path::new(ROOT).join("include").display()))
            .arg(static_library())
            .args(["-lpthread", "-ldl", "-lm", "-o"])
            .arg(&bin);
        let out = cmd.output().expect("run the C++ compiler");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success(),
            "compiling the renderer failed:\n{stderr}"
        );
        assert!(
            !stderr.contains("warning"),
            "the renderer compiles with warnings:\n{stderr}"
        );
        bin
    })
}

fn run(args: &[&str]) -> Output {
    Command::new(renderer())
        .args(args)
        .output()
        .expect("run the renderer")
}

fn out_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// Renders the built-in scene; returns the PNG file's bytes and the renderer's stdout.
fn render(name: &str, extra: &[&str]) -> (Vec<u8>, String) {
    let png = out_path(name);
    let png_arg = png.to_str().unwrap().to_string();
    let mut args = vec![
        "--size",
        "64",
        "--frames",
        "1",
        "--threads",
        "2",
        "--out",
        &png_arg,
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "render {args:?} failed ({:?}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    (std::fs::read(&png).expect("read the PNG"), stdout)
}

// ----------------------------------------------------------------------------------------------
// A PNG decoder for what the renderer writes (8-bit RGB, zlib with stored or fixed-Huffman
// blocks): every CRC, the Adler-32 and the filters are checked, so a corrupt file fails here.

fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                0xEDB8_8320 ^ (crc >> 1)
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn adler32(data: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in data {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

struct Bits<'a> {
    data: &'a [u8],
    pos: usize, // in bits
}

impl Bits<'_> {
    fn bit(&mut self) -> u32 {
        let byte = *self
            .data
            .get(self.pos / 8)
            .expect("deflate stream ends early");
        let b = (byte >> (self.pos % 8)) & 1;
        self.pos += 1;
        b as u32
    }
    fn bits(&mut self, n: u32) -> u32 {
        (0..n).fold(0, |acc, i| acc | (self.bit() << i))
    }
    /// Decodes one symbol of the fixed literal/length code (RFC 1951, 3.2.6).
    fn fixed_literal(&mut self) -> u32 {
        let mut code = 0u32;
        for len in 1..=9 {
            code = (code << 1) | self.bit();
            match len {
                7 if code <= 0x17 => return code + 256,
                8 if (0x30..=0xBF).contains(&code) => return code - 0x30,
                8 if (0xC0..=0xC7).contains(&code) => return code - 0xC0 + 280,
                9 if (0x190..=0x1FF).contains(&code) => return code - 0x190 + 144,
                _ => {}
            }
        }
        panic!("invalid fixed Huffman code");
    }
}

fn inflate(data: &[u8]) -> Vec<u8> {
    const LEN_BASE: [u32; 29] = [
        3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115,
        131, 163, 195, 227, 258,
    ];
    const LEN_EXTRA: [u32; 29] = [
        0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
    ];
    const DIST_BASE: [u32; 30] = [
        1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
        2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
    ];
    const DIST_EXTRA: [u32; 30] = [
        0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12,
        13, 13,
    ];
    let mut out = Vec::new();
    let mut r = Bits { data, pos: 0 };
    loop {
        let last = r.bit();
        match r.bits(2) {
            0 => {
                r.pos = r.pos.div_ceil(8) * 8;
                let len = r.bits(16);
                let nlen = r.bits(16);
                assert_eq!(len ^ 0xFFFF, nlen, "stored block LEN/NLEN mismatch");
                let start = r.pos / 8;
                out.extend_from_slice(&data[start..start + len as usize]);
                r.pos += 8 * len as usize;
            }
            1 => loop {
                let sym = r.fixed_literal();
                match sym {
                    0..=255 => out.push(sym as u8),
                    256 => break,
                    257..=285 => {
                        let l = (sym - 257) as usize;
                        let len = LEN_BASE[l] + r.bits(LEN_EXTRA[l]);
                        let mut d = 0u32;
                        for _ in 0..5 {
                            d = (d << 1) | r.bit();
                        }
                        let d = d as usize;
                        assert!(d < 30, "invalid distance code {d}");
                        let dist = (DIST_BASE[d] + r.bits(DIST_EXTRA[d])) as usize;
                        assert!(
                            dist <= out.len(),
                            "distance {dist} reaches before the start"
                        );
                        for _ in 0..len {
                            out.push(out[out.len() - dist]);
                        }
                    }
                    _ => panic!("invalid literal/length symbol {sym}"),
                }
            },
            t => panic!("deflate block type {t}: not what the renderer's writer emits"),
        }
        if last == 1 {
            return out;
        }
    }
}

struct Image {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Image {
    fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

fn decode_png(file: &[u8]) -> Image {
    assert_eq!(&file[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let mut pos = 8;
    let (mut width, mut height) = (0usize, 0usize);
    let mut idat = Vec::new();
    let mut types = Vec::new();
    while pos < file.len() {
        let len = u32::from_be_bytes(file[pos..pos + 4].try_into().unwrap()) as usize;
        let kind = &file[pos + 4..pos + 8];
        let body = &file[pos + 8..pos + 8 + len];
        let crc = u32::from_be_bytes(file[pos + 8 + len..pos + 12 + len].try_into().unwrap());
        assert_eq!(
            crc32(&file[pos + 4..pos + 8 + len]),
            crc,
            "CRC of chunk {kind:?}"
        );
        types.push(String::from_utf8_lossy(kind).into_owned());
        match kind {
            b"IHDR" => {
                assert_eq!(len, 13);
                width = u32::from_be_bytes(body[0..4].try_into().unwrap()) as usize;
                height = u32::from_be_bytes(body[4..8].try_into().unwrap()) as usize;
                assert_eq!(&body[8..13], &[8, 2, 0, 0, 0], "8-bit RGB, no interlace");
            }
            b"IDAT" => idat.extend_from_slice(body),
            b"IEND" => assert_eq!(len, 0),
            _ => {}
        }
        pos += 12 + len;
    }
    assert_eq!(pos, file.len(), "file ends on a chunk boundary");
    assert_eq!(
        types.first().map(String::as_str),
        Some("IHDR"),
        "IHDR first"
    );
    assert_eq!(types.last().map(String::as_str), Some("IEND"), "IEND last");
    assert_eq!(idat[0] & 0x0F, 8, "zlib: deflate");
    assert_eq!(
        ((idat[0] as u32) << 8 | idat[1] as u32) % 31,
        0,
        "zlib header check"
    );
    let raw = inflate(&idat[2..idat.len() - 4]);
    let adler = u32::from_be_bytes(idat[idat.len() - 4..].try_into().unwrap());
    assert_eq!(adler32(&raw), adler, "zlib Adler-32");
    let stride = 3 * width;
    assert_eq!(raw.len(), height * (stride + 1), "decompressed size");
    let mut rgb = vec![0u8; height * stride];
    for y in 0..height {
        let filter = raw[y * (stride + 1)];
        let line = &raw[y * (stride + 1) + 1..(y + 1) * (stride + 1)];
        for i in 0..stride {
            let a = if i >= 3 {
                rgb[y * stride + i - 3] as i32
            } else {
                0
            };
            let b = if y > 0 {
                rgb[(y - 1) * stride + i] as i32
            } else {
                0
            };
            let c = if y > 0 && i >= 3 {
                rgb[(y - 1) * stride + i - 3] as i32
            } else {
                0
            };
            let pred = match filter {
                0 => 0,
                1 => a,
                2 => b,
                3 => (a + b) / 2,
                4 => {
                    let p = a + b - c;
                    let (pa, pb, pc) = ((p - a).abs(), (p - b).abs(), (p - c).abs());
                    if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        b
                    } else {
                        c
                    }
                }
                f => panic!("row {y}: filter type {f}"),
            };
            rgb[y * stride + i] = (line[i] as i32 + pred) as u8;
        }
    }
    Image { width, height, rgb }
}

fn summary_value(stdout: &str, key: &str) -> u64 {
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or_else(|| panic!("no '{key}' line in:\n{stdout}"));
    line.split_whitespace().next().unwrap().parse().unwrap()
}

// ----------------------------------------------------------------------------------------------

#[test]
fn renders_the_builtin_scene_to_a_valid_png() {
    let (file, stdout) = render("builtin.png", &[]);
    let img = decode_png(&file);
    assert_eq!((img.width, img.height), (64, 64));

    // The camera frames the room from the front: the top corners look past the walls.
    assert_eq!(img.pixel(0, 0), BACKGROUND, "top-left corner is background");
    assert_eq!(
        img.pixel(63, 0),
        BACKGROUND,
        "top-right corner is background"
    );
    let pixels: Vec<[u8; 3]> = (0..64 * 64).map(|i| img.pixel(i % 64, i / 64)).collect();
    let misses = pixels.iter().filter(|&&p| p == BACKGROUND).count();
    let hit_pixels = summary_value(&stdout, "hit pixels: ") as usize;
    assert_eq!(
        misses,
        64 * 64 - hit_pixels,
        "background exactly where rays miss"
    );
    assert!(
        (64 * 64 / 5..64 * 64 * 4 / 5).contains(&hit_pixels),
        "{hit_pixels} hit pixels"
    );

    // Lambert with one light: lit surfaces are bright; shadowed ones get only the ambient term
    // (12% of the albedo, at most 0.11 linear, 94 in sRGB).
    let hits: Vec<[u8; 3]> = pixels.into_iter().filter(|&p| p != BACKGROUND).collect();
    let lit = hits.iter().filter(|p| p.iter().any(|&c| c >= 150)).count();
    let shadowed = hits.iter().filter(|p| p.iter().all(|&c| c <= 95)).count();
    assert!(lit > 100, "{lit} lit pixels");
    assert!(shadowed > 20, "{shadowed} shadowed pixels");

    for key in [
        "isa: ",
        "build: ",
        "memory: ",
        "fps: ",
        "Mrays/s: ",
        "hit pixels: ",
    ] {
        assert!(stdout.contains(key), "summary lacks '{key}':\n{stdout}");
    }
    assert!(stdout.contains("frame 1/1"), "progress line:\n{stdout}");
}

#[test]
fn packet_single_and_stream_give_identical_images() {
    // 62 is not a multiple of the 4x4 tile, so edge packets have inactive lanes; AO rays add
    // incoherent occlusion queries through the stream call.
    let args = ["--size", "62", "--ao", "2"];
    let (packet, _) = render(
        "mode-packet.png",
        &[&args[..], &["--mode", "packet"]].concat(),
    );
    let (single, _) = render(
        "mode-single.png",
        &[&args[..], &["--mode", "single"]].concat(),
    );
    let (stream, _) = render(
        "mode-stream.png",
        &[&args[..], &["--mode", "stream"]].concat(),
    );
    let (mailbox, _) = render("mode-mb.png", &[&args[..], &["--mailbox"]].concat());
    assert_eq!(decode_png(&packet).width, 62);
    assert!(packet == single, "packet and single images differ");
    assert!(packet == stream, "packet and stream images differ");
    assert!(packet == mailbox, "mailboxing changes the image");
}

/// `--instances N`: the model instanced on a grid, the same image from every mode, and the
/// memory line says how much less than N copies of the mesh it takes.
#[test]
fn instances_render_alike_in_every_mode_and_report_their_memory() {
    let args = ["--size", "62", "--ao", "1", "--instances", "9"];
    let (packet, out) = render("inst-packet.png", &args);
    let (single, _) = render(
        "inst-single.png",
        &[&args[..], &["--mode", "single"]].concat(),
    );
    let (stream, _) = render(
        "inst-stream.png",
        &[&args[..], &["--mode", "stream"]].concat(),
    );
    assert!(
        packet == single,
        "packet and single images of instances differ"
    );
    assert!(
        packet == stream,
        "packet and stream images of instances differ"
    );
    let line = out
        .lines()
        .find(|l| l.starts_with("instances: 9 of the model"))
        .unwrap_or_else(|| panic!("no instances line:\n{out}"));
    let less: f64 = line
        .rsplit_once(": ")
        .and_then(|(_, r)| r.strip_suffix("x less"))
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no 'N.Nx less' at the end of {line:?}"));
    assert!(less > 8.0, "{line}");
    let (one, _) = render("inst-none.png", &["--size", "62", "--ao", "1"]);
    assert!(
        one != packet,
        "9 instances drew the same image as the model"
    );
}

/// The first number on the `key` line of the renderer's summary, as a float.
fn summary_float(stdout: &str, key: &str) -> f64 {
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or_else(|| panic!("no '{key}' line in:\n{stdout}"));
    line.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn path_tracing_renders_accumulates_and_is_the_same_in_every_mode() {
    // 62 is not a multiple of the 4x4 tile (edge packets have inactive lanes); two paths per
    // pixel over two frames, two bounces each (the default).
    let args = ["--size", "62", "--pt", "--spp", "2", "--frames", "2"];
    let (single, stdout) = render(
        "pt-single.png",
        &[&args[..], &["--mode", "single"]].concat(),
    );
    let img = decode_png(&single);
    assert_eq!((img.width, img.height), (62, 62));
    assert!(stdout.contains("path tracing"), "{stdout}");
    assert!(stdout.contains("frame 2/2"), "progress line:\n{stdout}");
    assert!(summary_float(&stdout, "Mrays/s: ") > 0.0, "{stdout}");
    assert!(summary_float(&stdout, "fps: ") > 0.0, "{stdout}");
    let rays = stdout
        .lines()
        .find_map(|l| l.strip_prefix("rays per frame: "))
        .unwrap_or_else(|| panic!("no rays line in:\n{stdout}"));
    let counts: Vec<u64> = rays
        .split(", ")
        .map(|part| part.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(counts[0], 2 * 62 * 62, "primary rays: {rays}");
    assert!(
        counts[1] > 0 && counts[2] > 0,
        "bounce and shadow rays: {rays}"
    );
    assert_eq!(counts[3], counts[0] + counts[1] + counts[2], "{rays}");

    // The primary rays are the direct mode's: the background is where it is there.
    let (direct, _) = render("pt-direct.png", &["--size", "62"]);
    let direct = decode_png(&direct);
    let hit_pixels = summary_value(&stdout, "hit pixels: ") as usize;
    let mut misses = 0;
    for y in 0..62 {
        for x in 0..62 {
            let bg = img.pixel(x, y) == BACKGROUND;
            misses += bg as usize;
            assert_eq!(bg, direct.pixel(x, y) == BACKGROUND, "pixel ({x}, {y})");
        }
    }
    assert_eq!(
        misses,
        62 * 62 - hit_pixels,
        "background exactly where rays miss"
    );
    // Lit, not black: the sky and the light reach the surfaces.
    let bright = (0..62 * 62)
        .map(|i| img.pixel(i % 62, i / 62))
        .filter(|p| *p != BACKGROUND && p.iter().any(|&c| c >= 120))
        .count();
    assert!(
        bright > hit_pixels / 4,
        "{bright} of {hit_pixels} hit pixels bright"
    );

    // Every mode and thread count gives the same image (one random stream per path); the
    // frames accumulate, so one frame alone differs.
    for (name, extra) in [
        ("pt-stream.png", &["--mode", "stream"][..]),
        ("pt-packet.png", &["--mode", "packet"][..]),
        ("pt-default.png", &[][..]),
        ("pt-1-thread.png", &["--threads", "1"][..]),
        ("pt-mailbox.png", &["--mailbox"][..]),
    ] {
        let (other, _) = render(name, &[&args[..], extra].concat());
        assert!(
            other == single,
            "{extra:?} gives another image than --mode single"
        );
    }
    let (one, _) = render(
        "pt-one-frame.png",
        &[&args[..], &["--frames", "1"]].concat(),
    );
    assert!(one != single, "two frames give the image of one");
}

#[test]
fn bad_arguments_exit_2_with_one_line() {
    let cases: &[(&[&str], &str)] = &[
        (&["--size", "0"], "--size"),
        (&["--size", "12x"], "--size"),
        (&["--frames"], "--frames"),
        (&["--mode", "warp"], "--mode"),
        (&["--intersector", "magic"], "--intersector"),
        (&["--pt", "--spp", "0"], "--spp"),
        (&["--pt", "--bounces", "x"], "--bounces"),
        (&["--pt", "--ao", "2"], "--ao"),
        (&["--spp", "4"], "--spp"),
        (&["--bogus"], "--bogus"),
        (
            &["--obj", "/nonexistent/kdray/model.obj"],
            "/nonexistent/kdray/model.obj",
        ),
    ];
    for (args, names) in cases {
        let out = run(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(
            stderr.lines().count(),
            1,
            "{args:?}: one line, got:\n{stderr}"
        );
        assert!(
            stderr.contains(names),
            "{args:?}: message names '{names}': {stderr}"
        );
    }

    // A malformed model: the library's parse error, passed on.
    // Models without a triangle to trace, empty or not, the same way (no blank image).
    for (name, text, says) in [
        (
            "malformed.obj",
            "v 1 2\nf 1 2 3\n",
            "line 1: expected 3 numbers",
        ),
        ("empty.obj", "", "holds no triangle"),
        (
            "vertices-only.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
            "no face",
        ),
        (
            "degenerate.obj",
            "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n",
            "degenerate",
        ),
    ] {
        let bad = out_path(name);
        std::fs::write(&bad, text).unwrap();
        let out = run(&["--obj", bad.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: {stderr}");
        assert!(stderr.contains(says), "{name}: {stderr}");
        let _ = std::fs::remove_file(&bad);
    }
}

#[test]
fn the_default_scene_renders_the_same_with_the_default_and_the_watertight_test() {
    // At the main job's size: a ray leaking through a shared edge of the floor, a wall or the
    // knot shows as a pixel of another surface (the background's blue through the floor), and
    // the default test had nine of them here. What may differ is a shadow ray grazing a
    // silhouette, an ill-conditioned decision that the two tests round differently: the same
    // surface, lit in one image and in shadow in the other, so the same hue.
    let args = ["--size", "1024"];
    let (default, _) = render("default-triaccel.png", &args);
    let (watertight, _) = render(
        "default-watertight.png",
        &[&args[..], &["--intersector", "watertight"]].concat(),
    );
    let (a, b) = (decode_png(&default), decode_png(&watertight));
    assert_eq!((a.width, a.height), (b.width, b.height));
    let same_hue = |p: [u8; 3], q: [u8; 3]| {
        let (sp, sq) = (
            p.iter().map(|&c| c as f64).sum::<f64>().max(1.0),
            q.iter().map(|&c| c as f64).sum::<f64>().max(1.0),
        );
        p.iter()
            .zip(&q)
            .all(|(&c, &d)| (c as f64 / sp - d as f64 / sq).abs() < 0.02)
    };
    let (mut shadow, mut other) = (Vec::new(), Vec::new());
    for y in 0..a.height {
        for x in 0..a.width {
            let (p, q) = (a.pixel(x, y), b.pixel(x, y));
            // The two tests round t and u, v differently by an ulp or so: shading may move by a
            // level or two.
            if p.iter().zip(&q).any(|(&c, &d)| c.abs_diff(d) > 2) {
                let list = if same_hue(p, q) {
                    &mut shadow
                } else {
                    &mut other
                };
                list.push(((x, y), p, q));
            }
        }
    }
    assert!(
        other.is_empty(),
        "{} pixels show another surface with the default test than with the watertight one, \
         e.g. {:?}",
        other.len(),
        &other[..other.len().min(10)]
    );
    // Measured: 7 of 1,048,576 (shadow rays at the knot's and the sphere's silhouettes).
    assert!(
        shadow.len() <= 16,
        "{} pixels lit in one image and shadowed in the other, e.g. {:?}",
        shadow.len(),
        &shadow[..shadow.len().min(10)]
    );
}

/// `--animate`: the knot moves before every frame, the scene refit (by default) or rebuilt; the
/// last frame's image is the same whichever build and structures made it, and every frame
/// reports its build and trace time.
#[test]
fn animated_frames_refit_and_render_as_a_fresh_build_does() {
    let args = ["--size", "62", "--frames", "3", "--ao", "1"];
    // Both structures whatever KDRAY_STRUCTURES says: the kd-tree alone has nothing to refit.
    let both = ["--structures", "both"];
    let (refit, out) = render(
        "anim-refit.png",
        &[&args[..], &both, &["--animate"]].concat(),
    );
    let (fast, _) = render(
        "anim-fast.png",
        &[&args[..], &both, &["--animate", "fast"]].concat(),
    );
    let (wide, wide_out) = render(
        "anim-wide.png",
        &[&args[..], &["--animate", "refit", "--structures", "wide"]].concat(),
    );
    let (still, _) = render("anim-still.png", &args);
    for f in 1..=3 {
        let line = format!("frame {f}/3: update + build (refit)");
        assert!(out.contains(&line), "no '{line}':\n{out}");
        assert!(wide_out.contains(&line), "no '{line}':\n{wide_out}");
    }
    assert!(
        out.contains("animation: the knot's 48000 vertices"),
        "{out}"
    );
    assert!(refit == fast, "refit and FAST images differ");
    assert!(refit == wide, "the wide BVH's refit gives another image");
    assert!(refit != still, "the knot did not move");
    let e = run(&["--animate", "--obj", "x.obj"]);
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("--animate"));
}
