//! Spectral estimates of sampled signals: Welch's averaged periodogram (Hann window, 50 %
//! overlap, one-sided density) and the cross-spectrum with the convention of docs/model.md §7.2,
//! S_ab = E[X_a X_b*]. Used by the road checks and the PSD plots.

use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use std::f64::consts::PI;

fn segments(len: usize, seg: usize, overlap_quarters: usize) -> Vec<usize> {
    if overlap_quarters == 3 {
        // 75 % overlap with the segments spread evenly from the first to the last sample, so
        // that the whole record is used and the sum of squared Hann windows is nearly flat.
        if len <= seg {
            return vec![0];
        }
        let count = (len - seg).div_ceil(seg / 4) + 1;
        return (0..count)
            .map(|i| (i * (len - seg)) / (count - 1))
            .collect();
    }
    let step = seg / 2;
    let mut starts = Vec::new();
    let mut s = 0;
    while s + seg <= len {
        starts.push(s);
        s += step;
    }
    starts
}

/// One-sided cross-spectral density of `a` and `b` (E[A B*]); frequencies in Hz.
/// Segments of `seg` samples (at most the signal length), Hann window, mean removed per segment.
pub fn cross_spectrum(a: &[f64], b: &[f64], dt: f64, seg: usize) -> (Vec<f64>, Vec<Complex64>) {
    cross_spectrum_with(a, b, dt, seg, 2)
}

/// Welch with 75 % overlap over the whole record (for plots of short records).
pub fn welch_dense(x: &[f64], dt: f64, seg: usize) -> (Vec<f64>, Vec<f64>) {
    let (f, s) = cross_spectrum_with(x, x, dt, seg, 3);
    (f, s.into_iter().map(|z| z.re).collect())
}

fn cross_spectrum_with(
    a: &[f64],
    b: &[f64],
    dt: f64,
    seg: usize,
    overlap_quarters: usize,
) -> (Vec<f64>, Vec<Complex64>) {
    let len = a.len().min(b.len());
    let seg = seg.min(len).max(2);
    let window: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * crate::math::cos(2.0 * PI * i as f64 / seg as f64))
        .collect();
    let wss: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(seg);
    let nf = seg / 2 + 1;
    let mut acc = vec![Complex64::new(0.0, 0.0); nf];
    let starts = segments(len, seg, overlap_quarters);
    let spectrum = |x: &[f64]| -> Vec<Complex64> {
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let mut buf: Vec<Complex64> = x
            .iter()
            .zip(&window)
            .map(|(v, w)| Complex64::new((v - mean) * w, 0.0))
            .collect();
        fft.process(&mut buf);
        buf
    };
    for &s in &starts {
        let fa = spectrum(&a[s..s + seg]);
        let fb = spectrum(&b[s..s + seg]);
        for k in 0..nf {
            acc[k] += fa[k] * fb[k].conj();
        }
    }
    let scale = dt / (wss * starts.len().max(1) as f64);
    let freqs: Vec<f64> = (0..nf).map(|k| k as f64 / (seg as f64 * dt)).collect();
    let psd = acc
        .iter()
        .enumerate()
        .map(|(k, z)| {
            let one_sided = if k == 0 || (seg.is_multiple_of(2) && k == nf - 1) {
                1.0
            } else {
                2.0
            };
            z * (scale * one_sided)
        })
        .collect();
    (freqs, psd)
}

/// One-sided power spectral density by Welch's method.
pub fn welch(x: &[f64], dt: f64, seg: usize) -> (Vec<f64>, Vec<f64>) {
    let (f, s) = cross_spectrum(x, x, dt, seg);
    (f, s.into_iter().map(|z| z.re).collect())
}

/// One-sided periodogram of the whole record (rectangular window, mean removed): exact
/// Parseval, ∫ P df = mean square, for transients that a window would distort.
pub fn periodogram(x: &[f64], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().max(2);
    let mean = x.iter().sum::<f64>() / x.len().max(1) as f64;
    let mut buf: Vec<Complex64> = x.iter().map(|v| Complex64::new(v - mean, 0.0)).collect();
    buf.resize(n, Complex64::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(n)
        .process(&mut buf);
    let nf = n / 2 + 1;
    let scale = dt / n as f64;
    let freqs = (0..nf).map(|k| k as f64 / (n as f64 * dt)).collect();
    let p = (0..nf)
        .map(|k| {
            let one_sided = if k == 0 || (n.is_multiple_of(2) && k == nf - 1) {
                1.0
            } else {
                2.0
            };
            one_sided * scale * buf[k].norm_sqr()
        })
        .collect();
    (freqs, p)
}

/// Mean of `values` over the frequencies in [lo, hi).
pub fn band_average(freqs: &[f64], values: &[f64], lo: f64, hi: f64) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (f, v) in freqs.iter().zip(values) {
        if *f >= lo && *f < hi {
            s += v;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// ∫ PSD df by the trapezoidal rule on the given frequencies.
pub fn integrate(freqs: &[f64], psd: &[f64]) -> f64 {
    freqs
        .windows(2)
        .zip(psd.windows(2))
        .map(|(f, p)| 0.5 * (f[1] - f[0]) * (p[0] + p[1]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_power_lands_at_its_frequency_and_integrates_to_variance() {
        let dt = 1e-3;
        let n = 200_000;
        let x: Vec<f64> = (0..n)
            .map(|k| 2.0 * (2.0 * PI * 12.5 * k as f64 * dt).sin())
            .collect();
        let (f, p) = welch(&x, dt, 4096);
        let (imax, _) = p
            .iter()
            .enumerate()
            .fold((0, 0.0), |m, (i, v)| if *v > m.1 { (i, *v) } else { m });
        assert!((f[imax] - 12.5).abs() < 0.5);
        // Variance of 2 sin = 2.
        let var = integrate(&f, &p);
        assert!((var - 2.0).abs() < 0.02 * 2.0, "{var}");
    }
}
