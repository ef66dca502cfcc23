//! One number or the wheels' numbers at once.
//!
//! The tyre model is written once, over [`Lanes`], and compiled three times: for one
//! `f64` (a single tyre, with the standard library's functions) and for
//! `wide::f64x2` (two wheels in one pass, with SIMD polynomial `atan`, `sin`,
//! `cos` and `exp`) and for `wide::f64x4`. The model calls the four-wheel form:
//! the Magic Formula's eleven transcendental functions per tyre were most of
//! a step's work (`docs/lap.md`, "Speed"). Baseline x86-64 has two-lane
//! registers, so `f64x4` is two `f64x2` side by side: the same operations on
//! each lane, with twice the values live at once. The tyre model runs two
//! passes of `f64x2` on the baseline and one of `f64x4` in a function
//! compiled for AVX2 (`tyre.rs`).
//!
//! The SIMD functions are pure Rust compiled for the target's baseline
//! instruction set: unlike the C library's, which pick a code path by the
//! CPU's features, they give the same bits on every x86-64 machine. They
//! differ from the one-lane functions by about an ulp (the test below). They
//! are `wide`'s algorithms bit for bit (tests below, over random bit
//! patterns), with the steps that `wide` does in 64-bit integers (scalar code
//! without SSE4.1) done in floating point or with 32-bit shifts.

use std::ops::{Add, Div, Mul, Neg, Sub};

use bytemuck::cast;
use wide::{f64x2, f64x4, i64x2, i64x4, CmpGe, CmpGt, CmpLe, CmpLt};

/// Arithmetic on one lane (`f64`) or four (`f64x4`), with the functions the
/// tyre model needs.
pub(crate) trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// Which lanes hold a value (one `bool` per lane).
    type Mask: Copy;
    fn splat(x: f64) -> Self;
    fn atan(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn exp(self) -> Self;
    fn sqrt(self) -> Self;
    fn min_of(self, other: f64) -> Self;
    fn max_of(self, other: f64) -> Self;
    /// ±1 with the sign of `self` (also of a signed zero), as [`f64::signum`].
    fn signum(self) -> Self;
    /// The lanes that are positive and finite.
    fn positive_finite(self) -> Self::Mask;
    /// `self` where `mask` holds, `other` elsewhere.
    fn select(mask: Self::Mask, value: Self, other: Self) -> Self;
}

impl Lanes for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn atan(self) -> Self {
        f64::atan(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn min_of(self, other: f64) -> Self {
        self.min(other)
    }
    #[inline(always)]
    fn max_of(self, other: f64) -> Self {
        self.max(other)
    }
    #[inline(always)]
    fn signum(self) -> Self {
        f64::signum(self)
    }
    #[inline(always)]
    fn positive_finite(self) -> bool {
        self > 0.0 && self.is_finite()
    }
    #[inline(always)]
    fn select(mask: bool, value: Self, other: Self) -> Self {
        if mask {
            value
        } else {
            other
        }
    }
}

/// The SIMD lanes (`wide`'s types share these methods' names).
macro_rules! simd_lanes {
    ($t:ty, $sin_cos:ident, $atan:ident, $exp:ident) => {
        impl Lanes for $t {
            type Mask = $t;
            #[inline(always)]
            fn splat(x: f64) -> Self {
                <$t>::splat(x)
            }
            #[inline(always)]
            fn atan(self) -> Self {
                $atan(self)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                $sin_cos(self).0
            }
            #[inline(always)]
            fn cos(self) -> Self {
                $sin_cos(self).1
            }
            #[inline(always)]
            fn exp(self) -> Self {
                $exp(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn min_of(self, other: f64) -> Self {
                self.min(<$t>::splat(other))
            }
            #[inline(always)]
            fn max_of(self, other: f64) -> Self {
                self.max(<$t>::splat(other))
            }
            #[inline(always)]
            fn signum(self) -> Self {
                <$t>::ONE.copysign(self)
            }
            #[inline(always)]
            fn positive_finite(self) -> $t {
                // The same mask as `cmp_gt(0) & is_finite()`, without the
                // integer steps (NaN fails both comparisons).
                self.cmp_gt(<$t>::ZERO) & self.cmp_lt(<$t>::splat(f64::INFINITY))
            }
            #[inline(always)]
            fn select(mask: $t, value: Self, other: Self) -> Self {
                mask.blend(value, other)
            }
        }
    };
}

simd_lanes!(f64x2, sin_cos_x2, atan_x2, exp_x2);
simd_lanes!(f64x4, sin_cos_x4, atan_x4, exp_x4);

/// `wide`'s `sin_cos` bit for bit (Agner Fog's VCL algorithm), with
/// the quadrant count kept in floating point while it is small: on the
/// baseline x86-64 instruction set `wide` converts it to a 64-bit integer and
/// compares it lane by lane in scalar code, most of the function's work at the
/// tyre model's angles. Lanes at or beyond 2³¹ quadrants, and NaN, take
/// `wide`'s own function.
macro_rules! sin_cos_lanes {
    ($name:ident, $t:ty, $i:ty, $all:expr) => {
        #[inline(always)]
        #[allow(clippy::excessive_precision)] // `wide`'s coefficients, as written there
        fn $name(v: $t) -> ($t, $t) {
            const P0SIN: f64 = -1.66666666666666307295E-1;
            const P1SIN: f64 = 8.33333333332211858878E-3;
            const P2SIN: f64 = -1.98412698295895385996E-4;
            const P3SIN: f64 = 2.75573136213857245213E-6;
            const P4SIN: f64 = -2.50507477628578072866E-8;
            const P5SIN: f64 = 1.58962301576546568060E-10;
            const P0COS: f64 = 4.16666666666665929218E-2;
            const P1COS: f64 = -1.38888888888730564116E-3;
            const P2COS: f64 = 2.48015872888517045348E-5;
            const P3COS: f64 = -2.75573141792967388112E-7;
            const P4COS: f64 = 2.08757008419747316778E-9;
            const P5COS: f64 = -1.13585365213876817300E-11;
            const DP1: f64 = 7.853981554508209228515625E-1 * 2.;
            const DP2: f64 = 7.94662735614792836714E-9 * 2.;
            const DP3: f64 = 3.06161699786838294307E-17 * 2.;
            const TWO_OVER_PI: f64 = 2.0 / std::f64::consts::PI;
            /// 2⁵²: adding and subtracting it rounds a non-negative number below 2⁵²
            /// to an integer (`wide`'s `round` without SSE4.1).
            const MAGIC: f64 = 4503599627370496.0;
            let s = <$t>::splat;

            let xa = v.abs();
            let scaled = xa * s(TWO_OVER_PI);
            if scaled.cmp_lt(s(2147483648.0)).move_mask() != $all {
                return v.sin_cos();
            }
            // `scaled` ≥ +0, so `wide`'s round adds and subtracts the unsigned magic number.
            let y = scaled + s(MAGIC) - s(MAGIC);
            // y is an integer below 2³¹: the low bits of 2⁵² + y are the quadrant count q.
            let q: $i = cast(y + s(MAGIC));

            let x = xa - y * s(DP1);
            let x = x - y * s(DP2);
            let x = x - y * s(DP3);

            let x2 = x * x;
            let x4 = x2 * x2;
            let x8 = x4 * x4;
            // polynomial_5!(x2, ...) of `wide`: c3·x + c2, times x², plus (c5·x + c4)·x⁴ + (c1·x + c0)
            let poly = |c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, c5: f64| {
                (s(c3) * x2 + s(c2)) * x4 + ((s(c5) * x2 + s(c4)) * x8 + (s(c1) * x2 + s(c0)))
            };
            let sp = poly(P0SIN, P1SIN, P2SIN, P3SIN, P4SIN, P5SIN);
            let cp = poly(P0COS, P1COS, P2COS, P3COS, P4COS, P5COS);
            let sn = (x * x2) * sp + x;
            let cs = x4 * cp + (s(1.0) - x2 * s(0.5));

            // Odd quadrants swap sine and cosine: a full-lane mask from q's lowest bit.
            let swap: $t = cast((q << 63) >> 63);
            let sin1 = swap.blend(cs, sn);
            let sign_sin = (q << 62) ^ cast::<$t, $i>(v);
            let sin1 = sin1.flip_signs(cast(sign_sin));
            let cos1 = swap.blend(sn, cs);
            let sign_cos = ((q + <$i>::splat(1)) & <$i>::splat(2)) << 62;
            let cos1 = cos1 ^ cast::<$i, $t>(sign_cos);
            (sin1, cos1)
        }
    };
}

sin_cos_lanes!(sin_cos_x2, f64x2, i64x2, 0b11);
sin_cos_lanes!(sin_cos_x4, f64x4, i64x4, 0b1111);

/// `wide`'s `atan` bit for bit (Agner Fog's VCL algorithm, Cephes'
/// coefficients) with two steps made cheaper on baseline x86-64: the offset
/// `s + fac` added to the medium and big ranges is one constant per range
/// (the same sums, rounded once either way), and the sign mask comes from an
/// arithmetic shift alone.
macro_rules! atan_lanes {
    ($name:ident, $t:ty, $i:ty) => {
        #[inline(always)]
        #[allow(clippy::excessive_precision)] // `wide`'s coefficients, as written there
        fn $name(v: $t) -> $t {
            const MORE_BITS: f64 = 6.123233995736765886130E-17;
            const MORE_BITS_O2: f64 = 6.123233995736765886130E-17 * 0.5;
            const T3PO8: f64 = std::f64::consts::SQRT_2 + 1.0;
            const P4: f64 = -8.750608600031904122785E-1;
            const P3: f64 = -1.615753718733365076637E1;
            const P2: f64 = -7.500855792314704667340E1;
            const P1: f64 = -1.228866684490136173410E2;
            const P0: f64 = -6.485021904942025371773E1;
            const Q4: f64 = 2.485846490142306297962E1;
            const Q3: f64 = 1.650270098316988542046E2;
            const Q2: f64 = 4.328810604912902668951E2;
            const Q1: f64 = 4.853903996359136964868E2;
            const Q0: f64 = 1.945506571482613964425E2;
            /// `s + fac` of the medium range (`0.66 ≤ |x| ≤ 1 + √2`) and of the big one.
            const MEDIUM: f64 = std::f64::consts::FRAC_PI_4 + MORE_BITS_O2;
            const BIG: f64 = std::f64::consts::FRAC_PI_2 + MORE_BITS;
            let s = <$t>::splat;

            let t = v.abs();
            let notbig = t.cmp_le(s(T3PO8));
            let notsmal = t.cmp_ge(s(0.66));
            // small: 0 (+0 + +0); NaN: both masks clear, 0 as well
            let offset = notsmal & notbig.blend(s(MEDIUM), s(BIG));

            // small: z = t / 1; medium: z = (t − 1) / (t + 1); big: z = −1 / t
            let a = notbig & t;
            let a = notsmal.blend(a - s(1.0), a);
            let b = notbig & s(1.0);
            let b = notsmal.blend(b + t, b);
            let z = a / b;
            let zz = z * z;

            // polynomial_4!(zz, P0..P4) and polynomial_5n!(zz, Q0..Q4) of `wide`
            let x2 = zz * zz;
            let x4 = x2 * x2;
            let px = ((s(P3) * zz + s(P2)) * x2 + (s(P1) * zz + s(P0))) + s(P4) * x4;
            let qx = x2 * (zz * s(Q3) + s(Q2)) + (x4 * (s(Q4) + zz) + (zz * s(Q1) + s(Q0)));

            let re = (px / qx) * (z * zz) + z;
            let re = re + offset;
            // negative inputs: 0 − re (`wide`'s negation)
            let negative: $t = cast(cast::<$t, $i>(v) >> 63);
            negative.blend(<$t>::ZERO - re, re)
        }
    };
}

atan_lanes!(atan_x2, f64x2, i64x2);
atan_lanes!(atan_x4, f64x4, i64x4);

/// `wide`'s `exp` bit for bit (Agner Fog's VCL algorithm) with the range
/// check made of one comparison: `|x| < 708.39` already fails for NaN and
/// the infinities, so `wide`'s `& is_finite()` (integer steps on baseline
/// x86-64) changes no lane.
macro_rules! exp_lanes {
    ($name:ident, $t:ty, $i:ty) => {
        #[inline(always)]
        #[allow(clippy::excessive_precision)] // `wide`'s coefficients, as written there
        fn $name(v: $t) -> $t {
            const P2: f64 = 1.0 / 2.0;
            const P3: f64 = 1.0 / 6.0;
            const P4: f64 = 1. / 24.;
            const P5: f64 = 1. / 120.;
            const P6: f64 = 1. / 720.;
            const P7: f64 = 1. / 5040.;
            const P8: f64 = 1. / 40320.;
            const P9: f64 = 1. / 362880.;
            const P10: f64 = 1. / 3628800.;
            const P11: f64 = 1. / 39916800.;
            const P12: f64 = 1. / 479001600.;
            const P13: f64 = 1. / 6227020800.;
            const LN2D_HI: f64 = 0.693145751953125;
            const LN2D_LO: f64 = 1.42860682030941723212E-6;
            let s = <$t>::splat;

            let r = (v * s(std::f64::consts::LOG2_E)).round();
            let x = v - r * s(LN2D_HI);
            let x = x - r * s(LN2D_LO);
            // polynomial_13!(x, P2..P13) of `wide`
            let x2 = x * x;
            let x4 = x2 * x2;
            let x8 = x4 * x4;
            let z = x8
                * (x4 * (x * s(P13) + s(P12)) + (x2 * (x * s(P11) + s(P10)) + (x * s(P9) + s(P8))))
                + (x4 * (x2 * (x * s(P7) + s(P6)) + (x * s(P5) + s(P4)))
                    + (x2 * (x * s(P3) + s(P2)) + x));
            // 2^r: r + 1023 in the exponent field (`wide`'s vm_pow2n)
            let biased = r + (s(1023.0) + s(4503599627370496.0));
            let n2: $t = cast(cast::<$t, $i>(biased) << 52);
            let z = (z + s(1.0)) * n2;
            v.abs().cmp_lt(s(708.39)).blend(z, <$t>::ZERO)
        }
    };
}

exp_lanes!(exp_x2, f64x2, i64x2);
exp_lanes!(exp_x4, f64x4, i64x4);

/// `atan` of four numbers at once.
#[inline]
pub(crate) fn atan4(x: [f64; 4]) -> [f64; 4] {
    atan_x4(f64x4::from(x)).to_array()
}

/// `(sin, cos)` of four angles at once.
#[inline(always)]
pub(crate) fn sin_cos4(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    // Two passes of two lanes: the same lanes' operations, fewer values live.
    let (s01, c01) = sin_cos_x2(f64x2::from([x[0], x[1]]));
    let (s23, c23) = sin_cos_x2(f64x2::from([x[2], x[3]]));
    let ([s0, s1], [s2, s3]) = (s01.to_array(), s23.to_array());
    let ([c0, c1], [c2, c3]) = (c01.to_array(), c23.to_array());
    ([s0, s1, s2, s3], [c0, c1, c2, c3])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-lane functions agree with the standard library's over the
    /// range the tyre model uses them in.
    #[test]
    fn four_lanes_agree_with_one() {
        let mut worst: [f64; 4] = [0.0; 4];
        for k in -4000..=4000 {
            let x = k as f64 * 0.0025; // −10 … 10
            let v = f64x4::splat(x);
            let got = [v.atan(), v.sin(), v.cos(), (v * 0.5).exp()].map(|l| l.to_array()[0]);
            let want = [x.atan(), x.sin(), x.cos(), (x * 0.5).exp()];
            for i in 0..4 {
                let err = (got[i] - want[i]).abs() / want[i].abs().max(1e-3);
                worst[i] = worst[i].max(err);
            }
        }
        assert!(
            worst.iter().all(|&e| e < 1e-15),
            "relative errors {worst:?}"
        );
    }

    /// Bit patterns to try: the tyre model's range densely, then every scale.
    fn probes() -> Vec<f64> {
        let mut xs: Vec<f64> = (-40000..=40000).map(|k| k as f64 * 2.5e-4).collect();
        let mut bits: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..200_000 {
            // xorshift over all bit patterns: every exponent, NaNs and infinities
            bits ^= bits << 13;
            bits ^= bits >> 7;
            bits ^= bits << 17;
            xs.push(f64::from_bits(bits));
        }
        xs.extend([
            0.0,
            -0.0,
            f64::INFINITY,
            -f64::INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            1.0e300,
            3.0e9,
            2147483648.0 * std::f64::consts::FRAC_PI_2,
        ]);
        xs
    }

    /// The fast `sin_cos` gives `wide`'s bits for every input.
    #[test]
    fn sin_cos_is_wides_bit_for_bit() {
        for chunk in probes().chunks_exact(4) {
            let v = f64x4::from([chunk[0], chunk[1], chunk[2], chunk[3]]);
            let (s, c) = sin_cos_x4(v);
            let (ws, wc) = v.sin_cos();
            let bits = |l: f64x4| l.to_array().map(f64::to_bits);
            assert_eq!(bits(s), bits(ws), "sin of {chunk:?}");
            assert_eq!(bits(c), bits(wc), "cos of {chunk:?}");
            // and a fast lane next to a slow one
            let mixed = f64x4::from([chunk[0], 0.5, -1.25, chunk[3]]);
            assert_eq!(bits(sin_cos_x4(mixed).0), bits(mixed.sin_cos().0));
        }
    }

    /// The fast `atan`, `exp` (and two-lane `sin_cos`) give `wide`'s bits for every input.
    #[test]
    fn atan_and_exp_are_wides_bit_for_bit() {
        let bits2 = |l: f64x2| l.to_array().map(f64::to_bits);
        let bits4 = |l: f64x4| l.to_array().map(f64::to_bits);
        for chunk in probes().chunks_exact(4) {
            let v = f64x4::from([chunk[0], chunk[1], chunk[2], chunk[3]]);
            assert_eq!(bits4(atan_x4(v)), bits4(v.atan()), "atan of {chunk:?}");
            let w = f64x2::from([chunk[0], chunk[1]]);
            assert_eq!(bits2(atan_x2(w)), bits2(w.atan()), "atan of {chunk:?}");
            assert_eq!(bits4(exp_x4(v)), bits4(v.exp()), "exp of {chunk:?}");
            assert_eq!(bits2(exp_x2(w)), bits2(w.exp()), "exp of {chunk:?}");
            let (s, c) = sin_cos_x2(w);
            let (ws, wc) = w.sin_cos();
            assert_eq!(
                (bits2(s), bits2(c)),
                (bits2(ws), bits2(wc)),
                "sin_cos of {chunk:?}"
            );
        }
    }

    /// `positive_finite` is `wide`'s `cmp_gt(0) & is_finite()`.
    #[test]
    fn positive_finite_is_wides_mask() {
        for chunk in probes().chunks_exact(4) {
            let v = f64x4::from([chunk[0], chunk[1], chunk[2], chunk[3]]);
            let want = v.cmp_gt(f64x4::ZERO) & v.is_finite();
            assert_eq!(v.positive_finite().move_mask(), want.move_mask());
        }
    }

    #[test]
    fn signum_and_masks_match_the_scalar_rules() {
        let v = f64x4::from([-0.0, 0.0, -2.0, f64::INFINITY]);
        assert_eq!(Lanes::signum(v).to_array(), [-1.0, 1.0, -1.0, 1.0]);
        let live = v.positive_finite();
        let picked = <f64x4 as Lanes>::select(live, f64x4::splat(7.0), f64x4::ZERO);
        assert_eq!(picked.to_array(), [0.0, 0.0, 0.0, 0.0]);
        let w = f64x4::from([1.0, f64::NAN, 3.0, -1.0]);
        let picked = <f64x4 as Lanes>::select(w.positive_finite(), w, f64x4::ZERO);
        assert_eq!(picked.to_array(), [1.0, 0.0, 3.0, 0.0]);
        assert_eq!(Lanes::signum(-0.0_f64), -1.0);
    }
}
