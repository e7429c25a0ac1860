//! Elementary functions for the spatial robot's hot loop, in portable code:
//! the hyperbolic tangent of the robust term, and the sine and cosine of
//! Case S's reference.
//!
//! Why not the system's: a call into the C library is a call of its own,
//! compiled for the baseline CPU and one value at a time, and it was about
//! a seventh of a Case S period's instructions (callgrind: six `tanh`, three
//! `sin_cos`). These are plain arithmetic, always inlined into the AVX2
//! copies of [`crate::simd`] (which run the six `tanh` four values to an
//! instruction; the sine and cosine are one value, with no call); and being
//! Rust's own operations, they give the same bits on every machine and in
//! either copy, where the C library's results may differ between versions.
//! The planar instances keep the C library's functions, so paper mode's
//! numbers stay as they have always been.

use nalgebra::SVector;

/// `1 / k!` for `k = 0 ..= 18`: the Taylor coefficients of `exp`, and of
/// `sin` and `cos` with alternating signs.
const INV_FACTORIAL: [f64; 19] = {
    let mut c = [1.0; 19];
    let mut k = 1;
    while k < 19 {
        c[k] = c[k - 1] / k as f64;
        k += 1;
    }
    c
};

/// `ln 2` split so that `k * LN2_HI` is exact for `|k| < 2^11` (fdlibm's).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: added to a value below `2^51` in magnitude, it rounds it to
/// an integer held in the low bits.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// Beyond this `2 |x|`, `tanh(x)` rounds to `+-1` (`1 - tanh(20) < 2^-56`,
/// below half a unit in the last place of 1).
const SATURATED: f64 = 40.0;

/// `tanh` of every entry of `x`, within a few units in the last place of
/// the correctly rounded value (tested against the C library's), odd
/// exactly, `+-1` beyond `|x| = 20`, NaN for NaN.
///
/// As `E / (E + 2)` with `E = expm1(2 |x|)`, the sign put back; `expm1(y) =
/// 2^k expm1(r) + (2^k - 1)` with `y = k ln 2 + r`, `|r| <= ln 2 / 2`, and
/// `expm1(r)` its Taylor polynomial to `r^14 / 14!` (remainder below
/// `2e-17` relative), so small arguments keep their relative accuracy.
#[inline(always)]
pub fn tanh_each<const N: usize>(x: &SVector<f64, N>) -> SVector<f64, N> {
    // One simple pass per step, over all entries, so that the compiler
    // vectorises each.
    let mut y = [0.0; N];
    for i in 0..N {
        let a = 2.0 * x[i].abs();
        // A comparison, not `min`: NaN must stay NaN.
        y[i] = if a > SATURATED { SATURATED } else { a };
    }
    let mut kf = [0.0; N];
    let mut pow2 = [0.0; N];
    for i in 0..N {
        let t = y[i] * std::f64::consts::LOG2_E + ROUND;
        kf[i] = t - ROUND;
        // k in the low bits of t: 2^k from its exponent field.
        let k = t.to_bits().wrapping_sub(ROUND.to_bits());
        pow2[i] = f64::from_bits(k.wrapping_add(1023) << 52);
    }
    let mut r = [0.0; N];
    for i in 0..N {
        r[i] = (y[i] - kf[i] * LN2_HI) - kf[i] * LN2_LO;
    }
    let mut p = [INV_FACTORIAL[14]; N];
    for c in INV_FACTORIAL[1..14].iter().rev() {
        for i in 0..N {
            p[i] = p[i] * r[i] + c;
        }
    }
    let mut out = SVector::<f64, N>::zeros();
    for i in 0..N {
        let e = pow2[i] * (p[i] * r[i]) + (pow2[i] - 1.0);
        out[i] = (e / (e + 2.0)).copysign(x[i]);
    }
    out
}

/// `pi / 2` in three pieces of 33 bits (fdlibm's `pio2_1`, `pio2_2`,
/// `pio2_3`), so that `k` times each is exact for `|k| < 2^20`, and the
/// rest beyond them.
const PIO2: [f64; 3] = [
    f64::from_bits(0x3ff9_21fb_5440_0000),
    f64::from_bits(0x3dd0_b461_1a60_0000),
    f64::from_bits(0x3ba3_198a_2e00_0000),
];
const PIO2_REST: f64 = f64::from_bits(0x397b_839a_2520_49c1);

/// Largest `|x|` [`sin_cos`] reduces itself.
const REDUCED: f64 = 1e5;

/// `(sin x, cos x)`, within a few units in the last place (tested against
/// the C library's): `x = k pi/2 + r` with `|r| <= pi/4` (Cody and Waite's
/// reduction, `pi/2` in three exact pieces), then the Taylor polynomials of
/// `sin r` to `r^17` and `cos r` to `r^18` (remainders below `1e-19`) and
/// the quadrant's signs. Beyond `|x| = 1e5`, and for NaN and infinities,
/// the C library's.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() > REDUCED {
        return x.sin_cos();
    }
    let t = x * std::f64::consts::FRAC_2_PI + ROUND;
    let k = t - ROUND;
    let quadrant = t.to_bits() & 3;
    let r = ((x - k * PIO2[0]) - k * PIO2[1]) - k * PIO2[2];
    let r = r - k * PIO2_REST;
    let r2 = r * r;
    let c = &INV_FACTORIAL;
    // sin r / r = 1 - r^2/3! + ... + r^16/17!; cos r = 1 - r^2/2! + ... - r^18/18!.
    let mut ps = c[17];
    for j in (0..8).rev() {
        ps = c[2 * j + 1] - r2 * ps;
    }
    let mut pc = c[18];
    for j in (0..9).rev() {
        pc = c[2 * j] - r2 * pc;
    }
    let (sn, cs) = (r * ps, pc);
    match quadrant {
        0 => (sn, cs),
        1 => (cs, -sn),
        2 => (-sn, -cs),
        _ => (-cs, sn),
    }
}

/// Largest `|a|` [`sin_cos_small`] takes its polynomials for.
const SMALL_ANGLE: f64 = 0.1;

/// `(sin a, cos a)`: for `|a| <= 0.1` their Taylor polynomials (to `a^9`
/// and `a^10`; remainders below `3e-18` relative), otherwise the C
/// library's.
#[inline(always)]
pub fn sin_cos_small(a: f64) -> (f64, f64) {
    if a.is_nan() || a.abs() > SMALL_ANGLE {
        return a.sin_cos();
    }
    let a2 = a * a;
    let c = &INV_FACTORIAL;
    let s = a * (1.0 - a2 * (c[3] - a2 * (c[5] - a2 * (c[7] - a2 * c[9]))));
    let co = 1.0 - a2 * (c[2] - a2 * (c[4] - a2 * (c[6] - a2 * (c[8] - a2 * c[10]))));
    (s, co)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Units in the last place between `a` and `b`.
    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        let scale = f64::EPSILON * a.abs().max(b.abs());
        (a - b).abs() / scale
    }

    #[test]
    fn tanh_is_the_c_librarys_to_a_few_ulps() {
        // Logarithmically spaced magnitudes from 1e-300 to 50, both signs,
        // and a dense sweep of [-3, 3].
        let mut xs = Vec::new();
        let mut v = 1e-300f64;
        while v < 50.0 {
            xs.push(v);
            xs.push(-v);
            v *= 1.0 + 1.0 / 64.0;
        }
        for i in -30_000..=30_000 {
            xs.push(i as f64 * 1e-4 + 1.234_567e-6);
        }
        let mut worst: f64 = 0.0;
        for chunk in xs.chunks_exact(6) {
            let x = SVector::<f64, 6>::from_column_slice(chunk);
            let got = tanh_each(&x);
            for i in 0..6 {
                let want = x[i].tanh();
                let u = ulps(got[i], want);
                worst = worst.max(u);
                assert!(u <= 4.0, "tanh({}) = {} against {}", x[i], got[i], want);
            }
        }
        assert!(
            worst > 0.0,
            "no difference at all: the test compares nothing"
        );
    }

    #[test]
    fn tanh_edges() {
        let x = SVector::<f64, 8>::from_column_slice(&[
            0.0,
            -0.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            20.5,
            -1e300,
            f64::MIN_POSITIVE,
        ]);
        let t = tanh_each(&x);
        assert_eq!(t[0].to_bits(), 0.0f64.to_bits());
        assert_eq!(t[1].to_bits(), (-0.0f64).to_bits());
        assert_eq!((t[2], t[3]), (1.0, -1.0));
        assert!(t[4].is_nan());
        assert_eq!((t[5], t[6]), (1.0, -1.0));
        assert_eq!(t[7], f64::MIN_POSITIVE);
        // Odd to the bit.
        for v in [1e-9, 0.3, 0.5, 0.7, 1.0, 3.3, 17.0] {
            let p = tanh_each(&SVector::<f64, 1>::new(v))[0];
            let n = tanh_each(&SVector::<f64, 1>::new(-v))[0];
            assert_eq!(p.to_bits(), (-n).to_bits());
        }
    }

    #[test]
    fn sin_cos_is_the_c_librarys_to_a_few_ulps() {
        // Dense near zero, across many quadrants, and up to the reduction's
        // limit; errors relative to the value, or to 1e-16 near its zeros.
        let mut rng = crate::rng::Rng::new(31);
        let mut xs: Vec<f64> = (-40_000..=40_000).map(|i| i as f64 * 1e-3).collect();
        for _ in 0..200_000 {
            xs.push(rng.range(-1.0, 1.0) * 10f64.powf(rng.range(-8.0, 5.0)));
        }
        for k in 1..2000 {
            // Next to multiples of pi / 2, where the reduction cancels.
            let m = k as f64 * std::f64::consts::FRAC_PI_2;
            xs.extend([m, m.next_up(), -m]);
        }
        let mut worst: f64 = 0.0;
        for &x in &xs {
            let (s, c) = sin_cos(x);
            let (ws, wc) = x.sin_cos();
            for (got, want) in [(s, ws), (c, wc)] {
                let err = (got - want).abs() / want.abs().max(1e-16);
                worst = worst.max(err);
                assert!(err <= 4.0 * f64::EPSILON, "{x}: {got} against {want}");
            }
        }
        assert!(worst > 0.0);
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert_eq!(sin_cos(2e5), 2e5f64.sin_cos());
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::INFINITY).1.is_nan());
    }

    #[test]
    fn small_angles_are_the_c_librarys_to_a_few_ulps() {
        for i in -20_000..=20_000 {
            let a = i as f64 * 5e-6 + 3.1e-9;
            let (s, c) = sin_cos_small(a);
            let (ws, wc) = a.sin_cos();
            assert!(ulps(s, ws) <= 2.0, "sin({a}) = {s} against {ws}");
            assert!(ulps(c, wc) <= 2.0, "cos({a}) = {c} against {wc}");
        }
        // Larger angles are the C library's own.
        assert_eq!(sin_cos_small(0.25), 0.25f64.sin_cos());
        assert_eq!(sin_cos_small(-2.0), (-2.0f64).sin_cos());
        assert!(sin_cos_small(f64::NAN).0.is_nan());
        assert_eq!(sin_cos_small(0.0), (0.0, 1.0));
    }
}
