//! Which vector instructions the kernels run: one choice for the whole process, read once.
//!
//! Every kernel with more than one implementation (the sigmoid, the network's one-frame product,
//! the 8-frame tiles of the batch path, the batch network's matrix products) asks [`path`] which to
//! run, so one environment variable, [`ENV_VAR`] (`SKELFUSE_SIMD=portable|avx2|avx512`), selects
//! the code of every stage together. Unset, it is the widest path the CPU has ([`best`]); a path
//! the CPU lacks, or an unknown name, is refused by [`selected`] with a [`SimdError`] that names
//! what this CPU runs (the Python module raises it when imported), and [`path`] then runs the
//! portable code, which every CPU has: never an instruction the CPU lacks.
//!
//! The paths are different arithmetic for the same functions and agree within each kernel's stated
//! tolerance; saturation, NaN and denormals behave alike on all of them (see [`crate::sigmoid`]).

use std::sync::OnceLock;

/// The environment variable that selects the path (read once, at the first kernel call).
pub const ENV_VAR: &str = "SKELFUSE_SIMD";

/// A set of kernels, narrowest first (so `path() >= SimdPath::Avx2` asks for AVX2 or wider).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdPath {
    /// No intrinsics and no runtime feature: the code the compiler makes for the build's baseline
    /// (SSE2 on x86-64, NEON on aarch64).
    Portable,
    /// AVX2 with FMA, 8 f32 lanes (x86-64 since Haswell / Zen).
    Avx2,
    /// AVX-512F, 16 f32 lanes (x86-64 server CPUs, Zen 4 and later).
    Avx512,
}

impl SimdPath {
    /// Every path, narrowest first.
    pub const ALL: [SimdPath; 3] = [SimdPath::Portable, SimdPath::Avx2, SimdPath::Avx512];

    /// The name [`ENV_VAR`] takes and reports give (`portable`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Portable => "portable",
            SimdPath::Avx2 => "avx2",
            SimdPath::Avx512 => "avx512",
        }
    }

    /// The path called `name` (case and surrounding blanks ignored).
    pub fn from_name(name: &str) -> Option<SimdPath> {
        let name = name.trim().to_ascii_lowercase();
        SimdPath::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The widest path this CPU runs that is not wider than this one (a kernel asked for a path
    /// the CPU lacks runs that instead, never an instruction the CPU lacks). No allocation.
    #[inline]
    pub fn within_cpu(self) -> SimdPath {
        SimdPath::ALL.into_iter().rev().find(|p| *p <= self && p.runs_here()).unwrap_or(SimdPath::Portable)
    }

    /// Whether this CPU runs the path's instructions.
    pub fn runs_here(self) -> bool {
        match self {
            SimdPath::Portable => true,
            SimdPath::Avx2 => has_avx2_fma(),
            SimdPath::Avx512 => has_avx512f(),
        }
    }
}

impl std::fmt::Display for SimdPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A request in [`ENV_VAR`] that cannot be honoured.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimdError {
    /// Not one of the path names.
    #[error("{ENV_VAR}={got:?} is not a SIMD path: expected one of portable, avx2, avx512 (or unset for the best this CPU has: {best})")]
    Unknown {
        /// What the variable held.
        got: String,
        /// What unset would select.
        best: SimdPath,
    },
    /// A path whose instructions this CPU does not have.
    #[error("{ENV_VAR}={asked} asks for instructions this CPU does not have; it runs {}", names(supported()))]
    Unsupported {
        /// The path asked for.
        asked: SimdPath,
    },
}

fn names(paths: Vec<SimdPath>) -> String {
    paths.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
}

/// Every path this CPU runs, narrowest first (always at least [`SimdPath::Portable`]).
pub fn supported() -> Vec<SimdPath> {
    SimdPath::ALL.into_iter().filter(|p| p.runs_here()).collect()
}

/// The widest path this CPU runs: what [`path`] is when [`ENV_VAR`] is unset.
pub fn best() -> SimdPath {
    supported().into_iter().max().unwrap_or(SimdPath::Portable)
}

/// The path [`ENV_VAR`] asks for (its value, or unset/empty for [`best`]), checked against the CPU.
pub fn parse_request(value: Option<&str>) -> Result<SimdPath, SimdError> {
    let Some(value) = value.filter(|v| !v.trim().is_empty()) else { return Ok(best()) };
    let asked = SimdPath::from_name(value).ok_or_else(|| SimdError::Unknown { got: value.to_owned(), best: best() })?;
    if asked.runs_here() {
        Ok(asked)
    } else {
        Err(SimdError::Unsupported { asked })
    }
}

/// The path this process runs, from [`ENV_VAR`] as it was at the first call (read once).
pub fn selected() -> Result<SimdPath, SimdError> {
    static SELECTED: OnceLock<Result<SimdPath, SimdError>> = OnceLock::new();
    SELECTED.get_or_init(|| parse_request(std::env::var(ENV_VAR).ok().as_deref())).clone()
}

/// The path every kernel runs: [`selected`], or the portable code where that is an error (the
/// error is the caller's to report; the kernels never run instructions the CPU lacks). Cheap: one
/// load after the first call.
#[inline]
pub fn path() -> SimdPath {
    static PATH: OnceLock<SimdPath> = OnceLock::new();
    *PATH.get_or_init(|| selected().unwrap_or(SimdPath::Portable))
}

#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx2_fma() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn has_avx512f() -> bool {
    // The AVX-512 kernels use AVX2 code for what they do not have in 512 bits.
    std::arch::is_x86_feature_detected!("avx512f") && has_avx2_fma()
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx512f() -> bool {
    false
}

/// The CPU's model name as the OS reports it (`/proc/cpuinfo` on Linux, `sysctl` names elsewhere
/// are not read), or the architecture where it cannot be read.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| info.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_owned()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_order_is_narrowest_first() {
        for p in SimdPath::ALL {
            assert_eq!(SimdPath::from_name(p.name()), Some(p));
            assert_eq!(SimdPath::from_name(&format!(" {} ", p.name().to_uppercase())), Some(p));
        }
        assert!(SimdPath::Portable < SimdPath::Avx2 && SimdPath::Avx2 < SimdPath::Avx512);
        assert_eq!(SimdPath::from_name("sse"), None);
    }

    #[test]
    fn requests_are_checked_against_the_cpu() {
        assert_eq!(parse_request(None), Ok(best()));
        assert_eq!(parse_request(Some("")), Ok(best()));
        assert_eq!(parse_request(Some("portable")), Ok(SimdPath::Portable));
        let unknown = parse_request(Some("neon9")).unwrap_err();
        assert!(unknown.to_string().contains("\"neon9\"") && unknown.to_string().contains("portable, avx2, avx512"), "{unknown}");
        for p in SimdPath::ALL {
            match parse_request(Some(p.name())) {
                Ok(got) => assert!(got == p && p.runs_here()),
                Err(e) => {
                    assert!(!p.runs_here());
                    assert_eq!(e, SimdError::Unsupported { asked: p });
                    assert!(e.to_string().contains("this CPU does not have") && e.to_string().contains("portable"), "{e}");
                }
            }
        }
        assert!(supported().contains(&SimdPath::Portable) && supported().contains(&best()));
        for p in SimdPath::ALL {
            let runs = p.within_cpu();
            assert!(runs <= p && runs.runs_here() && (p.runs_here() == (runs == p)), "{p} -> {runs}");
        }
    }

    #[test]
    fn the_running_path_is_one_the_cpu_has() {
        assert!(path().runs_here());
        if let Ok(p) = selected() {
            assert_eq!(p, path());
        }
    }
}
