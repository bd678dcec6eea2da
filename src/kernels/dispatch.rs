//! Run-time choice of the kernel width: the widest instruction set the CPU has, detected once,
//! or the one `KDRAY_ISA=scalar|sse|avx2|avx512` forces. A forced value that is unknown, or that
//! this CPU (or target) cannot run, is refused: [`isa`] returns `InvalidArgument`, which
//! `Scene::build` passes on, so nothing is ever traced with a kernel the user did not ask for.

use crate::error::{Error, Result};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU8, Ordering};

/// A kernel width.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    Scalar,
    Sse41,
    Avx2,
    Avx512,
}

impl Isa {
    /// The name `isa_name()` / `kdr_isa_name()` report.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Sse41 => "sse4.1",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// Every width, narrowest first.
    pub const ALL: [Isa; 4] = [Isa::Scalar, Isa::Sse41, Isa::Avx2, Isa::Avx512];
}

/// The SIMD instruction sets, one row each: the one list every per-ISA entry point and every
/// dispatch `match` is generated from. A row is `[variant, feature, lanes, groups, lanes8]`: the
/// [`Isa`] variant, the `target_feature` its entry points are compiled with, its widest
/// [`Lanes`](super::Lanes) type and how many of them hold a 16-ray packet, and its 8-lane type
/// (the wide BVH's eight boxes: AVX-512F includes AVX2, whose register holds them).
/// `simd_isas!(m)` calls macro `m` once with every row; `m` makes the entry points (one module
/// per row, named after the variant, compiled with its feature) and the `match` over them.
/// Adding an instruction set is a row here, its `Lanes` implementation, and its detection.
macro_rules! simd_isas {
    ($m:ident) => {
        $m! {
            [Sse41, "sse4.1", __m128, 4, __m128]
            // POPCNT, BMI1 and LZCNT with the wide sets: `CpuFeatures::detect` requires them too.
            [Avx2, "avx2,popcnt,bmi1,lzcnt", __m256, 2, __m256]
            [Avx512, "avx512f,popcnt,bmi1,lzcnt", __m512, 1, __m256]
        }
    };
}
pub(crate) use simd_isas;

/// What the CPU offers, as far as the kernels care.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CpuFeatures {
    pub sse41: bool,
    pub avx2: bool,
    pub avx512f: bool,
}

impl CpuFeatures {
    /// No SIMD at all (a non-x86 target).
    pub const NONE: CpuFeatures = CpuFeatures {
        sse41: false,
        avx2: false,
        avx512f: false,
    };

    /// This CPU's features.
    pub fn detect() -> CpuFeatures {
        #[cfg(target_arch = "x86_64")]
        {
            // The bit counts the walks use on each child mask: every CPU with AVX2 has them, and
            // the AVX2 and AVX-512 entry points are compiled with them.
            let bits = is_x86_feature_detected!("popcnt")
                && is_x86_feature_detected!("bmi1")
                && is_x86_feature_detected!("lzcnt");
            CpuFeatures {
                sse41: is_x86_feature_detected!("sse4.1"),
                avx2: is_x86_feature_detected!("avx2") && bits,
                avx512f: is_x86_feature_detected!("avx512f") && bits,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            CpuFeatures::NONE
        }
    }

    pub fn has(self, isa: Isa) -> bool {
        match isa {
            Isa::Scalar => true,
            Isa::Sse41 => self.sse41,
            Isa::Avx2 => self.avx2,
            Isa::Avx512 => self.avx512f,
        }
    }

    /// The widest width available.
    pub fn best(self) -> Isa {
        *Isa::ALL
            .iter()
            .rev()
            .find(|&&i| self.has(i))
            .unwrap_or(&Isa::Scalar)
    }
}

/// The choice for a `KDRAY_ISA` value (`None`: unset) on a CPU with `cpu`'s features. Kept apart
/// from the environment and the cache so that tests can check the refusals directly.
pub fn choose(value: Option<&str>, cpu: CpuFeatures) -> Result<Isa> {
    let Some(value) = value else {
        return Ok(cpu.best());
    };
    let (isa, lacks) = match value.trim().to_ascii_lowercase().as_str() {
        "scalar" => (Isa::Scalar, ""),
        "sse" | "sse4.1" | "sse41" => (Isa::Sse41, "SSE4.1"),
        "avx2" => (Isa::Avx2, "AVX2 (with POPCNT, BMI1, LZCNT)"),
        "avx512" | "avx-512" | "avx512f" => (Isa::Avx512, "AVX-512F (with POPCNT, BMI1, LZCNT)"),
        _ => {
            return Err(Error::invalid_argument(format!(
                "KDRAY_ISA={value} is not one of scalar, sse, avx2, avx512"
            )));
        }
    };
    if !cpu.has(isa) {
        return Err(Error::invalid_argument(format!(
            "KDRAY_ISA={value} but this CPU lacks {lacks}"
        )));
    }
    Ok(isa)
}

static CHOICE: OnceLock<Result<Isa>> = OnceLock::new();

/// The width in force for this process: chosen on first use from `KDRAY_ISA` and the CPU, then
/// cached. An empty `KDRAY_ISA` counts as unset.
pub fn isa() -> Result<Isa> {
    CHOICE
        .get_or_init(|| {
            let var = std::env::var("KDRAY_ISA").ok();
            let value = var.as_deref().filter(|v| !v.trim().is_empty());
            let choice = choose(value, CpuFeatures::detect());
            let used = *choice.as_ref().unwrap_or(&Isa::Scalar);
            let index = Isa::ALL.iter().position(|&i| i == used).unwrap_or(0);
            CHOSEN.store(index as u8, Ordering::Relaxed);
            choice
        })
        .clone()
}

/// The width trace calls use. Scenes only build when [`isa`] succeeded, so the fallback to
/// scalar is never taken by a traced scene; it keeps this infallible. One relaxed load of the
/// choice's index in [`Isa::ALL`] once it is made: every single-ray call asks.
#[inline(always)]
pub fn isa_or_scalar() -> Isa {
    match Isa::ALL.get(CHOSEN.load(Ordering::Relaxed) as usize) {
        Some(&i) => i,
        None => first_isa_or_scalar(),
    }
}

/// [`isa_or_scalar`] before the choice is made: makes it.
#[cold]
#[inline(never)]
fn first_isa_or_scalar() -> Isa {
    isa().unwrap_or(Isa::Scalar)
}

/// The index in [`Isa::ALL`] of the width [`isa`] chose ([`Isa::Scalar`] when it refused), or
/// `u8::MAX` before it is chosen.
static CHOSEN: AtomicU8 = AtomicU8::new(u8::MAX);
