//! Runtime CPU dispatch for the integrators' hot loops: a second build for AVX2, taken where
//! the CPU has it (checked once per run: a cached atomic load).
//!
//! The caller passes its loop as an `#[inline(always)]` closure whose call tree is
//! `#[inline(always)]` too, so that all of it is compiled into each build. The builds give the
//! same numbers bit for bit: Rust lets LLVM neither reassociate nor contract floating-point
//! operations and `fma` is not enabled, so the wider vectors change the speed alone. The one
//! `unsafe` of the module is the call of the AVX2 build after the CPU said it has AVX2.
#![allow(unsafe_code)]

/// Run `f` in its AVX2 build where the CPU has AVX2 and `portable` is false, else portable.
#[inline(always)]
pub fn avx2_or_portable<R>(portable: bool, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        if !portable && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above), the one feature `avx2` assumes.
            return unsafe { avx2(f) };
        }
    }
    let _ = portable;
    f()
}
