//! The elementary functions of the evaluator, one definition each: the pure-Rust `libm`
//! (musl's algorithms) instead of the platform's C library. glibc picks FMA or AVX2 variants of
//! exp, log, pow, sin/cos and atan by CPU at load time, and those round differently for some
//! arguments; measured, 4 of 40 random weight sets got a different fitness with glibc's
//! variants switched off. `libm` is the same code on every machine (its only CPU dispatch is
//! for sqrt and fma, which are exact), so a fitness is the same bits everywhere.

#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}
#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}
#[inline]
pub fn log2(x: f64) -> f64 {
    libm::log2(x)
}
#[inline]
pub fn log10(x: f64) -> f64 {
    libm::log10(x)
}
/// x^y.
#[inline]
pub fn pow(x: f64, y: f64) -> f64 {
    libm::pow(x, y)
}
#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}
/// (sin x, cos x).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}
#[inline]
pub fn atan(x: f64) -> f64 {
    libm::atan(x)
}
/// √(a² + b²) without overflow.
#[inline]
pub fn hypot(a: f64, b: f64) -> f64 {
    libm::hypot(a, b)
}
