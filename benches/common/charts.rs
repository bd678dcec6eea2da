//! The growth charts (plotters, SVG and PNG): build time and trace speed against triangle
//! count, log-log, kdray beside Embree 3. Text needs a font: DejaVu Sans from Debian's
//! `fonts-dejavu-core` (or `$KDRAY_CHART_FONT`); without one the charts are skipped, saying so.

use plotters::prelude::*;
use std::path::Path;

/// Series of (triangles, value).
pub struct Data {
    pub kd_build: Vec<(f64, f64)>,
    pub em_build: Vec<(f64, f64)>,
    pub kd_mrays: Vec<(f64, f64)>,
    pub em_mrays: Vec<(f64, f64)>,
    /// Mrays per thread-CPU-second x threads.
    pub kd_cpu: Vec<(f64, f64)>,
    pub em_cpu: Vec<(f64, f64)>,
    pub kd_bytes: Vec<(f64, f64)>,
    pub em_bytes: Vec<(f64, f64)>,
    /// An animation frame's update and rebuild, ms: kdray FAST, REFIT (both structures),
    /// REFIT (the wide BVH alone), Embree's refit; and Embree's MEDIUM build.
    pub kd_fast: Vec<(f64, f64)>,
    pub kd_refit: Vec<(f64, f64)>,
    pub kd_refit_wide: Vec<(f64, f64)>,
    pub em_refit: Vec<(f64, f64)>,
    pub em_medium: Vec<(f64, f64)>,
}

const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

fn load_font() -> bool {
    let paths: Vec<String> = std::env::var("KDRAY_CHART_FONT")
        .into_iter()
        .chain(FONTS.iter().map(|s| s.to_string()))
        .collect();
    for p in &paths {
        if let Ok(bytes) = std::fs::read(p) {
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    println!(
        "  charts skipped: no font (apt-get install fonts-dejavu-core, or set KDRAY_CHART_FONT to a .ttf)"
    );
    false
}

pub fn draw(d: &Data, dir: &Path) {
    if d.kd_build.len() < 2 || !load_font() {
        return;
    }
    std::fs::create_dir_all(dir).unwrap();
    let build = dir.join("build_growth");
    let trace = dir.join("trace_growth");
    let n_log_n = |p: &[(f64, f64)]| -> Vec<(f64, f64)> {
        // N log N through the first kdray point, for the eye.
        let (x0, y0) = p[p.len() - 1];
        p.iter()
            .map(|&(x, _)| (x, y0 * x * x.ln() / (x0 * x0.ln())))
            .collect()
    };
    let build_series = vec![
        ("kdray build (HIGH)", RED, d.kd_build.clone()),
        ("Embree 3 build (HIGH)", BLUE, d.em_build.clone()),
        (
            "kdray FAST rebuild",
            RGBColor(230, 120, 40),
            d.kd_fast.clone(),
        ),
        (
            "Embree 3 MEDIUM build",
            RGBColor(60, 150, 220),
            d.em_medium.clone(),
        ),
        (
            "kdray REFIT (wide BVH refit + kd-tree FAST)",
            RGBColor(200, 60, 160),
            d.kd_refit.clone(),
        ),
        (
            "kdray REFIT (wide BVH alone)",
            RGBColor(140, 30, 110),
            d.kd_refit_wide.clone(),
        ),
        ("Embree 3 refit", RGBColor(20, 40, 140), d.em_refit.clone()),
        (
            "N log N (through kdray's largest)",
            RGBColor(150, 150, 150),
            n_log_n(&d.kd_build),
        ),
    ];
    let trace_series = vec![
        (
            "kdray packets (kdr_intersect16/occluded16)",
            RED,
            d.kd_mrays.clone(),
        ),
        (
            "Embree 3 rtcIntersect16/Occluded16",
            BLUE,
            d.em_mrays.clone(),
        ),
        (
            "kdray, per CPU-second x 2 (load-robust)",
            RGBColor(240, 150, 150),
            d.kd_cpu.clone(),
        ),
        (
            "Embree, per CPU-second x 2 (load-robust)",
            RGBColor(140, 160, 240),
            d.em_cpu.clone(),
        ),
    ];
    let bytes_note = match (d.kd_bytes.last(), d.em_bytes.last()) {
        (Some(k), Some(e)) => format!(
            "memory at {:.0}k triangles: kdray {:.1} B/tri, Embree {:.1} B/tri",
            k.0 / 1e3,
            k.1,
            e.1
        ),
        (Some(k), None) => format!(
            "memory at {:.0}k triangles: kdray {:.1} B/tri",
            k.0 / 1e3,
            k.1
        ),
        _ => String::new(),
    };
    for (path, title, ylabel, series, note, log_y) in [
        (
            &build,
            "Build time vs triangles (bumpy tori, all cores; animation frames: update + rebuild)",
            "build time, ms",
            &build_series,
            bytes_note.as_str(),
            true,
        ),
        (
            &trace,
            "Trace speed vs triangles (bumpy tori, 1024x1024 packets + shadows, 2 threads)",
            "Mrays/s (primary + shadow)",
            &trace_series,
            "same rays for both libraries, one process, alternating (benches/embree.sh)",
            false,
        ),
    ] {
        let svg = path.with_extension("svg");
        let png = path.with_extension("png");
        let r1 = chart(
            SVGBackend::new(&svg, (900, 590)).into_drawing_area(),
            title,
            ylabel,
            series,
            note,
            log_y,
        );
        let r2 = chart(
            BitMapBackend::new(&png, (900, 590)).into_drawing_area(),
            title,
            ylabel,
            series,
            note,
            log_y,
        );
        match (r1, r2) {
            (Ok(()), Ok(())) => println!("  chart: {} and .png", svg.display()),
            (a, b) => println!("  chart {} failed: {a:?} {b:?}", path.display()),
        }
    }
}

type Series = Vec<(&'static str, RGBColor, Vec<(f64, f64)>)>;

/// Draws one chart; `log_y` for a log-scale value axis (build time), else linear from 0.
fn chart<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    ylabel: &str,
    series: &Series,
    note: &str,
    log_y: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    area.fill(&WHITE).map_err(e)?;
    let pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.2.iter().copied()).collect();
    let (x0, x1) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (y0, y1) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let xfmt = |x: &f64| {
        if *x >= 1e6 {
            format!("{:.0}M", x / 1e6)
        } else {
            format!("{:.0}k", x / 1e3)
        }
    };
    // The two axis kinds are different types: one body, instantiated twice.
    macro_rules! body {
        ($yrange:expr) => {{
            let mut c = ChartBuilder::on(&area)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .margin_bottom(34)
                .x_label_area_size(45)
                .y_label_area_size(65)
                .build_cartesian_2d((x0 * 0.8..x1 * 1.25).log_scale(), $yrange)
                .map_err(e)?;
            c.configure_mesh()
                .x_desc("triangles")
                .y_desc(ylabel)
                .x_label_formatter(&xfmt)
                .y_labels(12)
                .y_label_formatter(&|y| format!("{y}"))
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            for (name, color, s) in series {
                if s.is_empty() {
                    continue;
                }
                let col = *color;
                c.draw_series(LineSeries::new(s.iter().copied(), col.stroke_width(2)))
                    .map_err(e)?
                    .label(*name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    });
                c.draw_series(s.iter().map(|&p| Circle::new(p, 4, col.filled())))
                    .map_err(e)?;
            }
            c.configure_series_labels()
                .position(if log_y {
                    SeriesLabelPosition::UpperLeft
                } else {
                    SeriesLabelPosition::UpperRight
                })
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(e)?;
        }};
    }
    if log_y {
        body!((y0 * 0.7..y1 * 1.4).log_scale());
    } else {
        body!(0.0..y1 * 1.15);
    }
    if !note.is_empty() {
        area.draw_text(
            note,
            &("sans-serif", 14).into_font().color(&BLACK),
            (90, 572),
        )
        .map_err(e)?;
    }
    area.present().map_err(e)?;
    Ok(())
}

/// Writes a grey image (`shade` per pixel, 0..1, row-major, `w` x `h`) as PNG: to look at what
/// a bench's camera sees.
pub fn snapshot(path: &Path, w: u32, h: u32, shade: &[f32]) {
    let area = BitMapBackend::new(path, (w, h)).into_drawing_area();
    for y in 0..h {
        for x in 0..w {
            let g = (255.0 * shade[(y * w + x) as usize].clamp(0.0, 1.0)) as u8;
            area.draw_pixel((x as i32, y as i32), &RGBColor(g, g, g))
                .unwrap();
        }
    }
    area.present().unwrap();
    println!("  image: {}", path.display());
}
