//! The Euler loop for platoons of up to [`WIDTH`] robots, one robot per AVX2 vector lane.
//!
//! A 3-robot rollout is a chain of dependent steps: each needs the last one's w. Written per
//! robot, the pair sums, the field and the update add a few tens of instructions per robot to
//! that chain's cost; here every one of them is one vector instruction for all robots (the
//! state in structure-of-arrays form, one `__m256d` per coordinate), so a step for 2, 3 or 4
//! robots costs about what a step for one does. (The compiler does not vectorise the lane-wise
//! scalar form of this loop by itself: it keeps the alpha function's branches, which guard a
//! division.) Every number is computed with the same IEEE operations in the same order as by
//! [`crate::field::Field::velocities`], [`crate::neighbors::pair_sums`] and
//! [`crate::integrate::euler_step`] (no fused multiply-adds), so results are bit-identical to
//! the general loop (tested in `sim::point`).

#![cfg(target_arch = "x86_64")]

use crate::field::Field;
use crate::integrate::State;
use crate::math::{Real, Vector, LANES};
use crate::path::Path;
use crate::repulsion::{Repulsion, RepulsionKind};
use crate::sim::point::{LaneRow, Recorder};
use crate::simd::{self, alpha_lanes, from_array, mask, splat, to_array, wrap_lanes};
use std::arch::x86_64::*;

/// Robots (lanes) of the loop: one AVX2 vector of f64, one [`LaneRow`] when recorded.
pub(crate) const WIDTH: usize = simd::WIDTH;
const _: () = assert!(WIDTH == crate::sim::point::LANE_ROW);

/// What the loop left: the step reached and whether every value stayed finite.
pub(crate) struct Done {
    pub step: u64,
    pub finite: bool,
}

pub(crate) use simd::available;

/// Sign bits where `on`: xor with it negates those lanes.
#[inline(always)]
fn negate(on: [bool; WIDTH]) -> __m256d {
    from_array(on.map(|b| if b { -0.0 } else { 0.0 }))
}

/// The pushes of the pairs (i, k), i < k, in two vectors: (0, 1), (0, 2), (0, 3), (1, 2) and
/// (1, 3), (2, 3): alpha(|d|) sign(d), d = wrap(w_i - w_k) (`neighbors::pair_sums`), zero for
/// pairs with a padding lane (`valid`), the second vector not computed for 3 robots or fewer.
/// # Safety
/// As [`run`].
#[inline(always)]
unsafe fn pushes<const PAPER: bool>(
    rep: &Repulsion,
    w: __m256d,
    period: Option<Real>,
    n: usize,
    valid: &[__m256d; 2],
) -> [__m256d; 2] {
    #[inline(always)]
    unsafe fn push<const PAPER: bool>(
        rep: &Repulsion,
        wi: __m256d,
        wk: __m256d,
        period: Option<Real>,
    ) -> __m256d {
        let d = wrap_lanes(_mm256_sub_pd(wi, wk), period);
        let a = alpha_lanes::<PAPER>(rep, _mm256_andnot_pd(splat(-0.0), d));
        // direction(d, i, k) for i < k: +1 above, -1 below and at a tie.
        _mm256_mul_pd(
            a,
            _mm256_blendv_pd(splat(-1.0), splat(1.0), _mm256_cmp_pd::<_CMP_GT_OQ>(d, splat(0.0))),
        )
    }
    // Lane selectors: (i0, i1, i2, i3) as 2-bit fields, lowest first.
    let low = push::<PAPER>(
        rep,
        _mm256_permute4x64_pd::<0b01_00_00_00>(w),
        _mm256_permute4x64_pd::<0b10_11_10_01>(w),
        period,
    );
    let high = if n > 3 {
        push::<PAPER>(
            rep,
            _mm256_permute4x64_pd::<0b00_00_10_01>(w),
            _mm256_permute4x64_pd::<0b00_00_11_11>(w),
            period,
        )
    } else {
        splat(0.0)
    };
    [_mm256_and_pd(low, valid[0]), _mm256_and_pd(high, valid[1])]
}

/// mu_i of every lane from the pair pushes: robot i receives +push from the pairs (i, k) and
/// -push from the pairs (k, i), summed in ascending k, as in `neighbors::pair_sums`.
/// # Safety
/// As [`run`].
#[inline(always)]
unsafe fn pair_sums<const PAPER: bool>(
    rep: &Repulsion,
    w: __m256d,
    period: Option<Real>,
    n: usize,
    valid: &[__m256d; 2],
) -> __m256d {
    if n < 2 {
        return splat(0.0);
    }
    let [p, q] = pushes::<PAPER>(rep, w, period, n, valid);
    // Partners in ascending order: robot 0 gets p01, p02, p03; robot 1 -p01, p12, p13;
    // robot 2 -p02, -p12, p23; robot 3 -p03, -p13, -p23.
    let first = _mm256_xor_pd(_mm256_permute4x64_pd::<0b10_01_00_00>(p), negate([false, true, true, true]));
    let second = _mm256_xor_pd(
        _mm256_blend_pd::<0b1000>(
            _mm256_permute4x64_pd::<0b11_11_11_01>(p),
            _mm256_permute4x64_pd::<0b00_00_00_00>(q),
        ),
        negate([false, false, true, true]),
    );
    let third = _mm256_xor_pd(
        _mm256_blend_pd::<0b0001>(
            _mm256_permute4x64_pd::<0b01_01_00_00>(q),
            _mm256_permute4x64_pd::<0b10_10_10_10>(p),
        ),
        negate([false, false, false, true]),
    );
    // The final + 0 turns a sum of -0 terms into the +0 that `pair_sums` leaves when it skips
    // zero terms; it changes no other value.
    _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(first, second), third), splat(0.0))
}

/// Runs `steps` Euler steps of the `n <= WIDTH` robots of `state` under `field` (`path` is its
/// path as the concrete type), recording every state whose step index (from `step`) is a
/// multiple of `every`. Stops after the first step that leaves a non-finite value.
///
/// # Safety
/// The CPU must support AVX2 ([`available`]).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn run<const D: usize, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    match field.repulsion.kind {
        RepulsionKind::Bounded => {
            run_with::<D, false, P, R>(field, path, state, dt, step, steps, every, frames)
        }
        RepulsionKind::Paper => run_with::<D, true, P, R>(field, path, state, dt, step, steps, every, frames),
    }
}

/// # Safety
/// As [`run`].
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn run_with<const D: usize, const PAPER: bool, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    mut step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    let n = state.w.len();
    assert!(n <= WIDTH);
    let (g, rep) = (field.gains, field.repulsion);
    let period = path.period();
    let mut target = state.target;
    // Padding lanes hold robot-free zeros; they never reach a sum or the state.
    let (mut w, mut x) = (simd::padded(&state.w), simd::coordinates(&state.x));
    let valid: [bool; WIDTH] = std::array::from_fn(|l| l < n);
    let robots = mask(valid);
    let pairs = [mask([n > 1, n > 2, n > 3, n > 2]), mask([n > 3, n > 3, false, false])];
    let mut phase = step % every;
    let mut finite = true;
    for _ in 0..steps {
        let mu = pair_sums::<PAPER>(&rep, w, period, n, &pairs);
        let mut wl = [0.0; LANES];
        wl[..WIDTH].copy_from_slice(&to_array(w));
        let (f, df) = path.eval_lanes_inline(&wl);
        let (f, df) = (simd::coordinates(&f[..WIDTH]), simd::coordinates(&df[..WIDTH]));
        let law = simd::terms(&g, &x, w, &f, &df, target.w_star, period, mu);
        let (ux, uw, repulsion, phi) = (law.ux, law.uw, law.repulsion, law.phi);
        if phase == 0 {
            let (xs, ps) = (x.map(to_array), phi.map(to_array));
            frames.record_lanes(&LaneRow {
                n,
                t: step as Real * dt,
                x: &xs,
                w: &to_array(w),
                w_star: target.w_star,
                repulsion: &to_array(repulsion),
                phi: &ps,
            });
        }
        phase += 1;
        if phase == every {
            phase = 0;
        }
        let probe;
        (x, w, probe) = simd::euler_update(&x, w, &ux, uw, dt, period);
        target.w_star = target.advanced(dt);
        step += 1;
        // Padding lanes do not count.
        if _mm256_movemask_pd(_mm256_and_pd(probe, robots)) != 0 {
            finite = false;
            break;
        }
    }
    let (wa, xa) = (to_array(w), x.map(to_array));
    for (i, (xi, wi)) in state.x.iter_mut().zip(&mut state.w).enumerate() {
        *wi = wa[i];
        *xi = Vector::<D>::from_fn(|d, _| xa[d][i]);
    }
    state.target = target;
    Done { step, finite }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::wrap;
    use std::f64::consts::{PI, TAU};

    /// Values every lane function must agree with its scalar original on: ordinary ones,
    /// the wrap and alpha boundaries, far outside a turn, and non-finite ones.
    fn awkward() -> Vec<Real> {
        let mut v = vec![0.0, -0.0, PI, -PI, TAU, -TAU, 3.0 * PI, -5.0 * PI, 1e9, -1e300, 0.15, 0.45, 0.05];
        v.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
        v.extend([PI.next_up(), PI.next_down(), (-PI).next_up(), (-PI).next_down()]);
        let mut z: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..400 {
            z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            v.push(((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0);
        }
        v
    }

    /// Every 4 consecutive values of `awkward()`, as lanes, through `f`; compared bit for bit
    /// with `g` on each value.
    fn same_bits(f: impl Fn(__m256d) -> __m256d, g: impl Fn(Real) -> Real) {
        let v = awkward();
        for block in v.windows(WIDTH) {
            let lanes: [Real; WIDTH] = block.try_into().unwrap();
            let got = to_array(f(from_array(lanes)));
            for (l, &x) in lanes.iter().enumerate() {
                let want = g(x);
                assert!(
                    got[l].to_bits() == want.to_bits() || (got[l].is_nan() && want.is_nan()),
                    "{x}: {} vs {want}",
                    got[l]
                );
            }
        }
    }

    #[test]
    fn lane_wrap_and_alpha_equal_the_scalar_functions() {
        if !available() {
            return;
        }
        for period in [Some(TAU), Some(3.0), None] {
            // SAFETY: AVX2 is available (checked above).
            same_bits(|a| unsafe { wrap_lanes(a, period) }, |a| period.map_or(a, |p| wrap(a, p)));
        }
        for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
            let rep = Repulsion::new(kind, 0.15, 0.05, 0.45, 10.0).unwrap();
            // SAFETY: as above.
            if kind == RepulsionKind::Paper {
                same_bits(|s| unsafe { alpha_lanes::<true>(&rep, s) }, |s| rep.alpha(s));
            } else {
                same_bits(|s| unsafe { alpha_lanes::<false>(&rep, s) }, |s| rep.alpha(s));
            }
        }
    }
}
