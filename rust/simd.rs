//! AVX2 building blocks of the vectorised stepping loops: one robot per f64 lane, the state
//! by coordinate (structure of arrays). Every function performs the same IEEE operations in
//! the same order as its scalar original (no fused multiply-adds), so the loops built from
//! them give results bit-identical to the scalar ones; tested here and in the loops' tests.
//!
//! They are `unsafe fn`s always inlined rather than `#[target_feature]` functions, which the
//! compiler may leave as calls (passing the vectors through memory); their callers are
//! compiled for AVX2, and the intrinsics inline into them.

#![cfg(target_arch = "x86_64")]

use crate::field::Gains;
use crate::math::{wrap, Real, Vector};
use crate::repulsion::Repulsion;
use std::arch::x86_64::*;

/// f64 lanes of one AVX2 vector.
pub(crate) const WIDTH: usize = 4;

/// Whether the vectorised (AVX2) code runs: when this CPU has AVX2 (the functions here and
/// their callers need it) and the environment variable `PLATOON_SIMD` is not `0`, `off` or
/// `scalar` (read once). Every vectorised loop has a scalar twin with the same bits; CI runs
/// the tests both ways.
pub(crate) fn available() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        let off = matches!(std::env::var("PLATOON_SIMD").as_deref(), Ok("0" | "off" | "scalar"));
        !off && std::arch::is_x86_feature_detected!("avx2")
    })
}

/// `v` in every lane (a plain copy: one broadcast instruction once inlined into AVX2 code, and
/// no AVX instruction of its own, so safe to call anywhere).
#[inline(always)]
pub(crate) fn splat(v: Real) -> __m256d {
    from_array([v; WIDTH])
}

#[inline(always)]
pub(crate) fn to_array(v: __m256d) -> [Real; WIDTH] {
    // SAFETY: both are 4 f64 in the same order.
    unsafe { std::mem::transmute(v) }
}

#[inline(always)]
pub(crate) fn from_array(a: [Real; WIDTH]) -> __m256d {
    // SAFETY: both are 4 f64 in the same order.
    unsafe { std::mem::transmute(a) }
}

/// A lane mask (all ones where `on`).
#[inline(always)]
pub(crate) fn mask(on: [bool; WIDTH]) -> __m256d {
    from_array(on.map(|b| f64::from_bits(if b { u64::MAX } else { 0 })))
}

/// `wrap(a, p)` lane by lane. Values inside (-p/2, p/2), the common case, are returned as they
/// are after a test the branch predictor learns (as the scalar `wrap`'s branches are), so the
/// step's chain of dependent operations does not wait on selects; lanes to wrap within a turn
/// (always, for differences of wrapped values) take a compare and a select, others (and NaN)
/// the scalar formula.
/// # Safety
/// The CPU must support AVX2: called from AVX2 code, into which it is inlined.
#[inline(always)]
pub(crate) unsafe fn wrap_lanes(a: __m256d, period: Option<Real>) -> __m256d {
    // SAFETY: the only precondition of these intrinsics (register-only AVX and AVX2
    // operations, no memory access) and of the helpers called is a CPU with AVX2, which the
    // caller guarantees (this function's contract).
    unsafe {
        let Some(p) = period else { return a };
        let (pv, half) = (splat(p), splat(0.5 * p));
        let abs = _mm256_andnot_pd(splat(-0.0), a);
        if _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(abs, half)) == 0b1111 {
            return a;
        }
        // NaN fails the comparison, so it takes the scalar path too.
        if _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(abs, pv)) != 0b1111 {
            return from_array(to_array(a).map(|v| wrap(v, p)));
        }
        let up = _mm256_blendv_pd(
            a,
            _mm256_add_pd(a, pv),
            _mm256_cmp_pd::<_CMP_LE_OQ>(a, _mm256_sub_pd(splat(0.0), half)),
        );
        _mm256_blendv_pd(up, _mm256_sub_pd(a, pv), _mm256_cmp_pd::<_CMP_GE_OQ>(a, half))
    }
}

/// The repulsion function lane by lane: `Repulsion::alpha_bounded` or `alpha_paper`, same
/// operations, the middle piece computed on every lane and then selected.
/// # Safety
/// The CPU must support AVX2: called from AVX2 code, into which it is inlined.
#[inline(always)]
pub(crate) unsafe fn alpha_lanes<const PAPER: bool>(rep: &Repulsion, s: __m256d) -> __m256d {
    let (r, rt, big_r, cap) = (splat(rep.r), splat(rep.r_top), splat(rep.big_r), splat(rep.alpha_max));
    // SAFETY: the CPU has AVX2 (this function's contract), all `alpha_radii` asks.
    unsafe { alpha_radii(PAPER, r, rt, big_r, cap, s) }
}

/// [`alpha_lanes`] with radii of each lane's own (r, r_top, R and the paper form's cap): the
/// one vector form of alpha, which the batch's lanes (a rollout per lane) use too.
/// # Safety
/// The CPU must support AVX2: called from AVX2 code, into which it is inlined.
#[inline(always)]
pub(crate) unsafe fn alpha_radii(
    paper: bool,
    r: __m256d,
    rt: __m256d,
    big_r: __m256d,
    cap: __m256d,
    s: __m256d,
) -> __m256d {
    // SAFETY: the only precondition of these intrinsics (register-only AVX and AVX2
    // operations, no memory access) and of the helpers called is a CPU with AVX2, which the
    // caller guarantees (this function's contract).
    unsafe {
        let (middle, near) = if paper {
            let one = splat(1.0);
            let m = _mm256_sub_pd(
                _mm256_div_pd(one, _mm256_sub_pd(s, r)),
                _mm256_div_pd(one, _mm256_sub_pd(big_r, r)),
            );
            // `f64::min(m, cap)` is the cap for a NaN m: minpd returns its second operand then.
            (_mm256_min_pd(m, cap), cap)
        } else {
            let m = _mm256_mul_pd(
                _mm256_div_pd(
                    _mm256_sub_pd(big_r, s),
                    _mm256_mul_pd(_mm256_sub_pd(s, rt), _mm256_sub_pd(big_r, r)),
                ),
                _mm256_sub_pd(r, rt),
            );
            (m, splat(1.0))
        };
        let a = _mm256_blendv_pd(middle, near, _mm256_cmp_pd::<_CMP_LE_OQ>(s, r));
        _mm256_blendv_pd(a, splat(0.0), _mm256_cmp_pd::<_CMP_GT_OQ>(s, big_r))
    }
}

/// Up to [`WIDTH`] values in lanes (missing lanes 0).
#[inline(always)]
pub(crate) fn padded(v: &[Real]) -> __m256d {
    from_array(std::array::from_fn(|l| if l < v.len() { v[l] } else { 0.0 }))
}

/// `v[l][d]` of up to [`WIDTH`] vectors by coordinate: lane l of entry d (missing lanes 0).
#[inline(always)]
pub(crate) fn coordinates<const D: usize>(v: &[Vector<D>]) -> [__m256d; D] {
    std::array::from_fn(|d| from_array(std::array::from_fn(|l| if l < v.len() { v[l][d] } else { 0.0 })))
}

/// The DGVF law of [`crate::field::Field::terms`] for one robot per lane.
pub(crate) struct Terms<const D: usize> {
    pub ux: [__m256d; D],
    pub uw: __m256d,
    pub repulsion: __m256d,
    pub phi: [__m256d; D],
}

/// [`crate::field::Field::terms`] lane by lane: u_x = s f' - k phi, u_w = (s - C Kw wrap(w - w*)
/// + Kw D mu) + (k phi) . f', phi = x - f.
/// # Safety
/// The CPU must support AVX2: called from AVX2 code, into which it is inlined.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn terms<const D: usize>(
    g: &Gains<D>,
    x: &[__m256d; D],
    w: __m256d,
    f: &[__m256d; D],
    df: &[__m256d; D],
    w_star: Real,
    period: Option<Real>,
    mu: __m256d,
) -> Terms<D> {
    // SAFETY: the only precondition of these intrinsics (register-only AVX and AVX2
    // operations, no memory access) and of the helpers called is a CPU with AVX2, which the
    // caller guarantees (this function's contract).
    unsafe {
        let speed = splat(g.speed);
        let to_target = wrap_lanes(_mm256_sub_pd(w, splat(w_star)), period);
        let mut ux = [splat(0.0); D];
        let mut phi = [splat(0.0); D];
        let mut dot = splat(0.0);
        for d in 0..D {
            phi[d] = _mm256_sub_pd(x[d], f[d]);
            let kphi = _mm256_mul_pd(splat(g.k[d]), phi[d]);
            ux[d] = _mm256_sub_pd(_mm256_mul_pd(df[d], speed), kphi);
            // nalgebra's dot: the products summed from the first.
            let p = _mm256_mul_pd(kphi, df[d]);
            dot = if d == 0 { p } else { _mm256_add_pd(dot, p) };
        }
        let repulsion = _mm256_mul_pd(splat(g.kw * g.d), mu);
        let uw = _mm256_add_pd(
            _mm256_add_pd(_mm256_sub_pd(speed, _mm256_mul_pd(splat(g.c * g.kw), to_target)), repulsion),
            dot,
        );
        Terms { ux, uw, repulsion, phi }
    }
}

/// [`crate::integrate::euler_update`] lane by lane: (x + u_x dt, wrap(w + wrap(dt u_w))), and a
/// mask of the lanes with a non-finite new value.
/// # Safety
/// The CPU must support AVX2: called from AVX2 code, into which it is inlined.
#[inline(always)]
pub(crate) unsafe fn euler_update<const D: usize>(
    x: &[__m256d; D],
    w: __m256d,
    ux: &[__m256d; D],
    uw: __m256d,
    dt: Real,
    period: Option<Real>,
) -> ([__m256d; D], __m256d, __m256d) {
    // SAFETY: the only precondition of these intrinsics (register-only AVX and AVX2
    // operations, no memory access) and of the helpers called is a CPU with AVX2, which the
    // caller guarantees (this function's contract).
    unsafe {
        let dtv = splat(dt);
        let dw = wrap_lanes(_mm256_mul_pd(dtv, uw), period);
        let w = wrap_lanes(_mm256_add_pd(w, dw), period);
        // v - v is 0 for every finite v, NaN otherwise.
        let mut probe = _mm256_sub_pd(w, w);
        let x: [__m256d; D] = std::array::from_fn(|d| {
            let xd = _mm256_add_pd(x[d], _mm256_mul_pd(ux[d], dtv));
            probe = _mm256_add_pd(probe, _mm256_sub_pd(xd, xd));
            xd
        });
        (x, w, _mm256_cmp_pd::<_CMP_NEQ_UQ>(probe, splat(0.0)))
    }
}
