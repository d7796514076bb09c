//! Dense linear algebra the numerics need beyond faer's public API: the reordered real Schur
//! form (`schur`), quasi-triangular Sylvester/Lyapunov solves (`lyap`) and the matrix
//! exponential (`expm`). Small helpers for faer matrices live here too.

pub mod dense;
pub mod expm;
pub mod fma;
#[cfg(target_arch = "x86_64")]
mod inverse_zmm;
pub mod lyap;
pub mod schur;

/// The test matrices' entries: a fixed LCG in [-0.5, 0.5), so every test sees the same data.
#[cfg(test)]
pub(crate) mod test_rng {
    pub fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }
}

use faer::{Mat, MatRef};

/// A failed dense decomposition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinalgError {
    #[error("the matrix has non-finite entries")]
    NotFinite,
    #[error("the QR iteration of the real Schur form did not converge")]
    NoConvergence,
    #[error("a Schur reordering swap was rejected as too ill-conditioned")]
    SwapRejected,
    #[error("the Sylvester/Lyapunov equation is singular (eigenvalues λ_i + λ_j ≈ 0)")]
    SingularSylvester,
    #[error(
        "the closed loop is unstable (max Re of its poles {0:.3e}): it has no stationary response"
    )]
    Unstable(f64),
    #[error("the time domain steps at most 64 states; this loop has {0}")]
    TooManyStates(usize),
    #[error("the road ends {0} samples before the preview horizon of its last step")]
    RoadTooShort(usize),
    /// The estimated preview needs the filter on its own design plant and no force the filter
    /// does not model (the evaluator refuses the configs where that fails).
    #[error("an estimated road preview needs {0}: the road estimate would otherwise depend on the command")]
    EstimateSeesCommand(&'static str),
}

impl From<schur::SchurError> for LinalgError {
    fn from(e: schur::SchurError) -> Self {
        match e {
            schur::SchurError::NotFinite => LinalgError::NotFinite,
            schur::SchurError::SwapRejected { .. } => LinalgError::SwapRejected,
            _ => LinalgError::NoConvergence,
        }
    }
}

/// Column-major copy of a faer matrix.
pub fn to_colmajor(m: MatRef<'_, f64>) -> Vec<f64> {
    let (r, c) = (m.nrows(), m.ncols());
    let mut v = Vec::with_capacity(r * c);
    for j in 0..c {
        for i in 0..r {
            v.push(m[(i, j)]);
        }
    }
    v
}

/// faer matrix from a column-major slice.
pub fn from_colmajor(v: &[f64], r: usize, c: usize) -> Mat<f64> {
    Mat::from_fn(r, c, |i, j| v[i + j * r])
}

/// Frobenius norm (a fixed-order loop: the same on every machine).
pub fn fro(m: MatRef<'_, f64>) -> f64 {
    dense::nrm2(&to_colmajor(m))
}

/// True if every entry is finite.
pub fn all_finite(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

/// Eigenvalues (re, im) of a real square matrix, from its real Schur form.
pub fn eigenvalues(m: MatRef<'_, f64>) -> Result<Vec<(f64, f64)>, LinalgError> {
    let n = m.nrows();
    let s = schur::real_schur(&to_colmajor(m), n)?;
    Ok(s.eigenvalues())
}

/// (M + Mᵀ)/2.
pub fn symmetrize(m: &mut Mat<f64>) {
    let n = m.nrows();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}
