//! Which of our own kernels run: the build targets baseline x86-64 (any x86-64 CPU: a farm node
//! without AVX2 runs it), and the hot loops of our own (the RBF kernel of the detail models,
//! `detail::kernel`) are also compiled for AVX2 + FMA, chosen at run time on a CPU that has
//! them. faer and pulp dispatch their own kernels at run time the same way.
//!
//! `SKELCACHE_CPU=baseline` forces the baseline kernels (to measure them, or to rule them out);
//! any other value, or none, takes the fastest the CPU has.

use std::sync::OnceLock;

/// The kernels in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// SSE2, what every x86-64 CPU has (and every kernel elsewhere).
    Baseline,
    /// AVX2 and FMA (x86-64-v3).
    Avx2Fma,
}

impl Kernels {
    pub fn name(self) -> &'static str {
        match self {
            Kernels::Baseline => "baseline",
            Kernels::Avx2Fma => "avx2+fma",
        }
    }
}

/// The choice for a request (`SKELCACHE_CPU`'s value) on a CPU that has AVX2 and FMA or not.
pub fn choose(requested: Option<&str>, has_avx2_fma: bool) -> Kernels {
    match requested.map(str::trim) {
        Some(r) if r.eq_ignore_ascii_case("baseline") => Kernels::Baseline,
        _ if has_avx2_fma => Kernels::Avx2Fma,
        _ => Kernels::Baseline,
    }
}

fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The kernels of this process, chosen once.
pub fn kernels() -> Kernels {
    static CHOSEN: OnceLock<Kernels> = OnceLock::new();
    *CHOSEN.get_or_init(|| choose(std::env::var("SKELCACHE_CPU").ok().as_deref(), has_avx2_fma()))
}

/// A function compiled twice, for baseline x86-64 and for AVX2 + FMA, the second called when
/// `kernels()` chose it. The body is inlined into both, so that its loops (and what they inline)
/// are vectorised for each target.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn body($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2_fma($($arg: $ty),*) -> $ret {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if $crate::cpu::kernels() == $crate::cpu::Kernels::Avx2Fma {
                // SAFETY: kernels() chose this only on a CPU that has AVX2 and FMA.
                return unsafe { avx2_fma($($arg),*) };
            }
            body($($arg),*)
        }
    };
}
pub(crate) use multiversion;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baseline_is_chosen_when_asked_or_when_the_cpu_lacks_avx2() {
        assert_eq!(choose(Some("baseline"), true), Kernels::Baseline);
        assert_eq!(choose(Some(" Baseline "), true), Kernels::Baseline);
        assert_eq!(choose(None, false), Kernels::Baseline);
        // Asking for more than the CPU has never gives it: an illegal instruction, not a kernel.
        assert_eq!(choose(Some("avx2"), false), Kernels::Baseline);
        assert_eq!(choose(None, true), Kernels::Avx2Fma);
        assert_eq!(choose(Some(""), true), Kernels::Avx2Fma);
    }
}
