//! The Gauss–Jordan inverse of a matrix of at most 32 rows (`dense::gauss_jordan_inverse`) in
//! AVX-512 registers, bit for bit the portable elimination.
//!
//! Why by hand: the portable elimination interchanges the pivot row with a scalar swap in
//! every column and writes each column's entry in the pivot row as a scalar; compiled for
//! AVX-512 it ran at a quarter of the products' rate, its instructions mostly blends, moves
//! and stalled loads. Here the rows stay where they are (implicit pivoting: the pivot is
//! looked for among the rows not yet used, in the order the interchanges would have put them
//! in), so a column's step is a load, a product, a subtraction whose pivot-row lane is
//! replaced by the new entry in the same masked instruction, and a store; the rows and the
//! final column interchanges are put in order once, when the inverse is copied out. Every
//! entry sees the portable elimination's multiplies and subtractions in its order (no fused
//! multiply-add), and the pivots are the same (a maximum does not depend on the order; ties go
//! to the first row in the interchanged order). The tests of `dense` compare it with the
//! textbook elimination bit for bit.

use std::arch::x86_64::*;

/// Lanes of the vector `c` (rows 8c … 8c + 7) that are set in the row mask `rows`.
#[inline(always)]
fn lanes(rows: u32, c: usize) -> __mmask8 {
    (rows >> (8 * c)) as __mmask8
}

/// The inverse of the n × n column-major `a` (n ≤ LD), in place; `false` for a refused pivot
/// (not finite, or not above `rel_pivot` times the largest before it), `a` then undefined.
/// Whether the result is finite is the caller's check.
///
/// # Safety
/// The CPU must support AVX-512F; `LD` is 8, 16, 24 or 32, the least of them ≥ n.
#[target_feature(enable = "avx512f")]
pub unsafe fn gauss_jordan<const LD: usize>(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    assert!(LD.is_multiple_of(8) && LD <= 32 && n <= LD && n + 8 > LD && a.len() == n * n);
    let chunks = LD / 8;
    // The columns padded to LD rows (zero below n), so that every step is whole vectors.
    let mut store = [[0.0f64; LD]; LD];
    let buf = store.as_mut_ptr() as *mut f64;
    let real = if n == 32 { u32::MAX } else { (1u32 << n) - 1 };
    for j in 0..n {
        for c in 0..chunks {
            let v = _mm512_maskz_loadu_pd(lanes(real, c), a.as_ptr().add(j * n + 8 * c));
            _mm512_storeu_pd(buf.add(j * LD + 8 * c), v);
        }
    }
    // perm[i]: the row that the interchanges would have moved to position i; at[r]: its inverse.
    let (mut perm, mut at, mut rows) = ([0usize; 32], [0usize; 32], [0usize; 32]);
    for i in 0..n {
        perm[i] = i;
        at[i] = i;
    }
    let mut unused = real;
    let mut scale = 0.0f64;
    let mut mk = [_mm512_setzero_pd(); 4];
    for k in 0..n {
        let col = buf.add(k * LD);
        // The largest |a_ik| among the rows not yet used (NaN passed over: max(x, m) is m
        // when x is NaN), and the rows that hold it.
        let mut m = _mm512_setzero_pd();
        for c in 0..chunks {
            mk[c] = _mm512_loadu_pd(col.add(8 * c));
            m = _mm512_mask_max_pd(m, lanes(unused, c), _mm512_abs_pd(mk[c]), m);
        }
        let best = _mm512_reduce_max_pd(m);
        let mut hits = 0u32;
        for c in 0..chunks {
            let eq = _mm512_mask_cmp_pd_mask::<_CMP_EQ_OQ>(
                lanes(unused, c),
                _mm512_abs_pd(mk[c]),
                _mm512_set1_pd(best),
            );
            hits |= (eq as u32) << (8 * c);
        }
        scale = scale.max(best);
        if !(best.is_finite() && best > rel_pivot * scale) {
            return false;
        }
        // A tie goes to the first of the rows in the interchanged order.
        let r = if hits.count_ones() == 1 {
            hits.trailing_zeros() as usize
        } else {
            (k..n)
                .map(|i| perm[i])
                .find(|&r| hits & (1 << r) != 0)
                .unwrap_or(perm[k])
        };
        let p = at[r];
        rows[k] = p;
        perm.swap(k, p);
        at[perm[k]] = k;
        at[perm[p]] = p;
        unused &= !(1u32 << r);
        let off = !(1u32 << r);
        let inv = 1.0 / *col.add(r);
        let (vinv, minus) = (_mm512_set1_pd(inv), _mm512_set1_pd(-inv));
        // Column k + 1 first: the next pivot search waits for it, and then runs while the
        // other columns are updated.
        let first = if k + 1 < n { k + 1 } else { k };
        for t in 0..n {
            let j = match t {
                0 => first,
                t if t <= first => t - 1,
                t => t,
            };
            let col = buf.add(j * LD);
            if j == k {
                // −mk_i · inv (as mk_i · (−inv), the same number: a product's rounding does
                // not depend on the signs), and inv in the pivot row.
                for c in 0..chunks {
                    let v = _mm512_mask_mul_pd(vinv, lanes(off, c), mk[c], minus);
                    _mm512_storeu_pd(col.add(8 * c), v);
                }
            } else {
                // a_ij − mk_i · akj, and akj in the pivot row.
                let akj = _mm512_set1_pd(*col.add(r) * inv);
                for c in 0..chunks {
                    let v = _mm512_loadu_pd(col.add(8 * c));
                    let v = _mm512_mask_sub_pd(akj, lanes(off, c), v, _mm512_mul_pd(mk[c], akj));
                    _mm512_storeu_pd(col.add(8 * c), v);
                }
            }
        }
    }
    // The rows in the interchanged order, and the row interchanges of A undone as column
    // interchanges of A⁻¹ in reverse order: column j of the result is column from[j].
    let mut from = [0usize; 32];
    for (j, f) in from.iter_mut().enumerate().take(n) {
        *f = j;
    }
    for k in (0..n).rev() {
        from.swap(k, rows[k]);
    }
    for j in 0..n {
        let src = buf.add(from[j] * LD);
        for i in 0..n {
            a[j * n + i] = *src.add(perm[i]);
        }
    }
    true
}
