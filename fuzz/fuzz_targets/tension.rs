//! The two tension distributions on arbitrary 6 x 8 problems: a result or a
//! typed error, never a panic or a NaN; a feasible result is within its
//! bounds and supplies the wrench.
#![no_main]

use _core::tension::{closed_form, min_norm};
use libfuzzer_sys::fuzz_target;
use nalgebra::{SMatrix, SVector};

fuzz_target!(|data: &[u8]| {
    // 48 + 6 + 2 numbers from the bytes (8 per f64), finite ones only.
    let mut vals = data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()));
    let mut next = || vals.next().filter(|v| v.is_finite() && v.abs() < 1e6);
    let mut w = SMatrix::<f64, 6, 8>::zeros();
    for x in w.iter_mut() {
        let Some(v) = next() else { return };
        *x = v;
    }
    let mut f = SVector::<f64, 6>::zeros();
    for x in f.iter_mut() {
        let Some(v) = next() else { return };
        *x = v;
    }
    let (Some(a), Some(b)) = (next(), next()) else {
        return;
    };
    let (lo, hi) = (a.min(b), a.max(b));
    let (lo, hi) = (SVector::repeat(lo), SVector::repeat(hi));
    for d in [min_norm(&w, &f, &lo, &hi), closed_form(&w, &f, &lo, &hi)]
        .into_iter()
        .flatten()
    {
        assert!(d.tensions.iter().all(|t| t.is_finite()));
        assert!(d.tensions.iter().all(|&t| t >= lo[0] && t <= hi[0]));
        if d.feasible {
            // The contract: feasible to 1e-9 x max(1, |bounds|) on each
            // tension (then clamped), so the wrench is met to that times |W|.
            let bound = 1.0f64.max(hi[0].abs()).max(lo[0].abs());
            let tol = 1e-6 * (1.0 + f.norm() + w.norm() * bound) + 1e-8 * w.norm() * bound;
            assert!((w * d.tensions - f).norm() <= tol);
        }
    }
});
