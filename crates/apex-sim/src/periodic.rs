//! Remainders of periodic quantities (lap positions, angles, spline
//! parameters) that skip `fmod` where they can, with its bits.

/// `x.rem_euclid(period)` (period > 0), bit for bit, without its `fmod`
/// where `x` is within two periods of 0. `fmod` is exact: below one period
/// it returns `x` itself, between one and two `x ∓ period`, which the
/// subtraction gives exactly there (Sterbenz's lemma); `rem_euclid` then adds
/// a period to a negative remainder. (At `x = −period` `fmod` gives −0, kept
/// as the general case.) Wrapped lap positions, angles and spline parameters
/// are almost always that close.
#[inline]
pub(crate) fn rem_euclid_near(x: f64, period: f64) -> f64 {
    if (0.0..period).contains(&x) {
        x
    } else if x < 0.0 && x > -period {
        x + period
    } else if x >= period && x < 2.0 * period {
        x - period
    } else if x < -period && x > -2.0 * period {
        (x + period) + period
    } else {
        x.rem_euclid(period)
    }
}

/// An angle wrapped to (−π, π]: headings compared or made continuous.
#[inline]
pub(crate) fn wrap_to_pi(a: f64) -> f64 {
    let x = rem_euclid_near(a + std::f64::consts::PI, std::f64::consts::TAU) - std::f64::consts::PI;
    if x <= -std::f64::consts::PI {
        x + std::f64::consts::TAU
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bits_of_rem_euclid() {
        let periods = [std::f64::consts::TAU, 3_908.397_1, 0.1, 1.0e-3];
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for &p in &periods {
            let mut xs = vec![
                0.0,
                -0.0,
                p,
                -p,
                p * (1.0 - f64::EPSILON),
                -p * 0.5,
                2.0 * p,
                -2.0 * p,
            ];
            xs.extend([
                2.0 * p * (1.0 - f64::EPSILON),
                -2.0 * p * (1.0 - f64::EPSILON),
                p * (1.0 + f64::EPSILON),
            ]);
            xs.extend([f64::MIN_POSITIVE, -f64::MIN_POSITIVE, 1e300, -1e300]);
            for _ in 0..20_000 {
                // Mostly within a period or two of the range, some far out.
                let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
                let scale = if next() % 8 == 0 { 1e6 } else { 3.0 };
                xs.push((u - 0.5) * 2.0 * scale * p);
            }
            for x in xs {
                assert_eq!(
                    rem_euclid_near(x, p).to_bits(),
                    x.rem_euclid(p).to_bits(),
                    "{x} mod {p}"
                );
            }
        }
    }
}
