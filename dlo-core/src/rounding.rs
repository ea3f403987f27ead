//! `floor` without a libm call, bit for bit the same as the standard library's.
//!
//! On baseline x86-64 (no SSE4.1, so no `roundsd`) `f64::floor` and `f32::floor` compile to
//! calls into libm; in the per-pixel and per-sample loops (the undistortion map, the
//! bilinear sampling of the objective) the call is a measurable share of the time. These use the
//! truncating float-to-int conversion (one instruction) and a correction, which is exact for
//! every finite value of magnitude below 2^52 (2^23 for `f32`): there the truncated value is an
//! integer representable in both types, and the correction adds or subtracts exactly 1. Larger
//! magnitudes are integers already (returned as they are), and NaN and the infinities go to the
//! standard library. The sign of a zero result is the argument's (`floor(-0.0) = -0.0`), as
//! the standard library's. (`undistort::snap` has its own rounding-free form.)

/// 2^52: from here on every `f64` is an integer.
pub(crate) const F64_INTEGRAL: f64 = 4_503_599_627_370_496.0;
/// 2^23: from here on every `f32` is an integer.
const F32_INTEGRAL: f32 = 8_388_608.0;

/// `x.floor()`, bit for bit.
#[inline]
pub fn floor(x: f64) -> f64 {
    if x.abs() < F64_INTEGRAL {
        let t = (x as i64) as f64;
        let r = if t > x { t - 1.0 } else { t };
        // only x = -0.0 gives a zero with the wrong sign (+0.0); copysign fixes it and keeps
        // every other result (whose sign is the argument's already)
        r.copysign(x)
    } else if x.is_finite() {
        x
    } else {
        x.floor()
    }
}

/// `x.floor()` for `f32`, bit for bit.
#[inline]
pub fn floor_f32(x: f32) -> f32 {
    if x.abs() < F32_INTEGRAL {
        let t = (x as i32) as f32;
        let r = if t > x { t - 1.0 } else { t };
        r.copysign(x)
    } else if x.is_finite() {
        x
    } else {
        x.floor()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn edge_cases() -> Vec<f64> {
        let mut v = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            0.9999999999999999,
            -0.9999999999999999,
            1e-300,
            -1e-300,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            639.0,
            639.5,
            -639.5,
            F64_INTEGRAL,
            -F64_INTEGRAL,
            F64_INTEGRAL - 0.5,
            -(F64_INTEGRAL - 0.5),
            F64_INTEGRAL - 1.0,
            F64_INTEGRAL + 1.0,
            2.0 * F64_INTEGRAL,
            9.3e18,
            -9.3e18,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for k in -70i32..70 {
            let p = 2f64.powi(k);
            for x in [p, -p, p + 0.5, -p - 0.5, p - 0.5, -p + 0.5] {
                // the neighbouring floats (a wrap gives a NaN, which is skipped)
                v.extend([
                    x,
                    f64::from_bits(x.to_bits().wrapping_add(1)),
                    f64::from_bits(x.to_bits().wrapping_sub(1)),
                ]);
            }
        }
        v
    }

    #[test]
    fn floor_matches_the_standard_library_on_edge_cases() {
        for x in edge_cases().into_iter().filter(|x| !x.is_nan()) {
            assert_eq!(floor(x).to_bits(), x.floor().to_bits(), "floor({x:e})");
            let y = x as f32;
            assert_eq!(
                floor_f32(y).to_bits(),
                y.floor().to_bits(),
                "floor_f32({y:e})"
            );
        }
        assert!(floor(f64::NAN).is_nan() && floor_f32(f32::NAN).is_nan());
    }

    proptest! {
        #[test]
        fn floor_matches_the_standard_library_on_any_bits(bits in any::<u64>(), b32 in any::<u32>()) {
            let x = f64::from_bits(bits);
            if !x.is_nan() {
                prop_assert_eq!(floor(x).to_bits(), x.floor().to_bits());
            }
            let y = f32::from_bits(b32);
            if !y.is_nan() {
                prop_assert_eq!(floor_f32(y).to_bits(), y.floor().to_bits());
            }
        }

        #[test]
        fn floor_matches_the_standard_library_on_pixels(x in -2000.0f64..2000.0) {
            prop_assert_eq!(floor(x).to_bits(), x.floor().to_bits());
            let y = x as f32;
            prop_assert_eq!(floor_f32(y).to_bits(), y.floor().to_bits());
        }
    }
}
