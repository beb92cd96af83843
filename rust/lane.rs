//! The number types the per-robot mathematics ([`crate::law`]) is written over: `f64`, one
//! robot, and [`F64x4`], four robots in the lanes of one AVX2 vector. The approach of
//! nalgebra's `SimdRealField` and of `std::simd`: one generic formula, compiled once per type.
//!
//! Every operation of [`Lane`] is one IEEE operation per lane, the same for both types (no
//! fused multiply-adds, the same comparison semantics, `min` as `minpd`), so a formula gives
//! the same bits in either: the scalar loops and the vectorised ones are bit-identical by
//! construction, which the loops' tests check.

use crate::math::Real;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// f64 lanes of one AVX2 vector ([`F64x4`]).
pub(crate) const WIDTH: usize = 4;

/// A number of one or more lanes, each an `f64`.
pub(crate) trait Lane:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// A mask: one truth value per lane.
    type Mask: Copy;
    /// `v` in every lane, of the same kind as `self` (for [`F64x4`], that of a CPU with AVX2).
    fn splat(self, v: Real) -> Self;
    /// |self| (the sign bit cleared).
    fn abs(self) -> Self;
    /// `self < o` lane by lane (false for NaN).
    fn lt(self, o: Self) -> Self::Mask;
    /// `self <= o` (false for NaN).
    fn le(self, o: Self) -> Self::Mask;
    /// `self > o` (false for NaN).
    fn gt(self, o: Self) -> Self::Mask;
    /// `self >= o` (false for NaN).
    fn ge(self, o: Self) -> Self::Mask;
    /// `self != o` (true for NaN).
    fn ne(self, o: Self) -> Self::Mask;
    /// Whether every lane of `m` is true.
    fn all(m: Self::Mask) -> bool;
    /// `yes` where `m`, `no` elsewhere.
    fn choose(m: Self::Mask, yes: Self, no: Self) -> Self;
    /// `if self < o { self } else { o }` lane by lane (`minpd`: `o` when either is NaN).
    fn min(self, o: Self) -> Self;
    /// `f` applied to each lane (the slow path of a formula, for rare lanes).
    fn map(self, f: impl Fn(Real) -> Real) -> Self;
}

impl Lane for Real {
    type Mask = bool;
    #[inline(always)]
    fn splat(self, v: Real) -> Self {
        v
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Real::abs(self)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn ne(self, o: Self) -> bool {
        self != o
    }
    #[inline(always)]
    fn all(m: bool) -> bool {
        m
    }
    #[inline(always)]
    fn choose(m: bool, yes: Self, no: Self) -> Self {
        if m {
            yes
        } else {
            no
        }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        if self < o {
            self
        } else {
            o
        }
    }
    #[inline(always)]
    fn map(self, f: impl Fn(Real) -> Real) -> Self {
        f(self)
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::{Avx2, F64x4, Mask4};

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Lane, WIDTH};
    use crate::math::{Real, Vector};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// Proof that this CPU has AVX2: made only by [`Avx2::detect`] (which checks) or by
    /// [`Avx2::here`] (callable without `unsafe` only from AVX2 code). Every [`F64x4`] and
    /// [`Mask4`] carries one, so their operations, AVX2 instructions, are safe.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Avx2(());

    impl Avx2 {
        /// The proof, in an AVX2 function: a safe `#[target_feature]` function, which safe
        /// code can call only from functions compiled for AVX2 themselves (the compiler checks
        /// it), so no `unsafe` is needed where the vectorised loops take their token.
        #[target_feature(enable = "avx2")]
        #[inline]
        pub(crate) fn here() -> Avx2 {
            Avx2(())
        }

        /// `v` in every lane.
        #[inline(always)]
        pub(crate) fn splat(self, v: Real) -> F64x4 {
            self.array([v; WIDTH])
        }

        /// Lane l holds `a[l]` (a plain copy: no AVX instruction of its own, so the compiler
        /// picks the loads or the broadcast).
        #[inline(always)]
        pub(crate) fn array(self, a: [Real; WIDTH]) -> F64x4 {
            // SAFETY: both are 4 f64 in the same order.
            F64x4(unsafe { std::mem::transmute::<[Real; WIDTH], __m256d>(a) }, self)
        }

        /// The four values `v[0..4]` (`vmovupd`; a slice reference, so always in bounds).
        #[inline(always)]
        pub(crate) fn load(self, v: &[Real; WIDTH]) -> F64x4 {
            // SAFETY: `v` is 4 readable f64 (no alignment needed), on a CPU with AVX2.
            F64x4(unsafe { _mm256_loadu_pd(v.as_ptr()) }, self)
        }

        /// The four values `v[at..at + 4]`, unchecked (`vmovupd`): for the inner loops whose
        /// bounds are proven once before them (`neighbors::sums_lanes`), where a check per
        /// load cost some 5% of a random start's step.
        /// # Safety
        /// `at + 4 <= v.len()`.
        #[inline(always)]
        pub(crate) unsafe fn load_unchecked(self, v: &[Real], at: usize) -> F64x4 {
            debug_assert!(at + WIDTH <= v.len());
            // SAFETY: entries at..at + 4 lie within `v` (the caller's word), on a CPU with AVX2.
            F64x4(unsafe { _mm256_loadu_pd(v.as_ptr().add(at)) }, self)
        }

        /// Up to [`WIDTH`] values in lanes (missing lanes 0).
        #[inline(always)]
        pub(crate) fn padded(self, v: &[Real]) -> F64x4 {
            self.array(std::array::from_fn(|l| if l < v.len() { v[l] } else { 0.0 }))
        }

        /// `v[l][d]` of up to [`WIDTH`] vectors by coordinate: lane l of entry d (missing
        /// lanes 0).
        #[inline(always)]
        pub(crate) fn coordinates<const D: usize>(self, v: &[Vector<D>]) -> [F64x4; D] {
            std::array::from_fn(|d| {
                self.array(std::array::from_fn(|l| if l < v.len() { v[l][d] } else { 0.0 }))
            })
        }

        /// A lane mask from a vector of all-ones and all-zeros lanes (an integer comparison's
        /// result, as the batch's ranks make).
        #[inline(always)]
        pub(crate) fn mask_of(self, m: __m256d) -> Mask4 {
            Mask4(m, self)
        }

        /// The proof, when this CPU has AVX2 and `PLATOON_SIMD` does not turn the vectorised
        /// loops off, for values made outside AVX2 code ([`crate::cpu::available`]).
        pub(crate) fn detect() -> Option<Avx2> {
            crate::cpu::available().then_some(Avx2(()))
        }

        /// A lane mask, true where `on`.
        #[inline(always)]
        pub(crate) fn mask(self, on: [bool; WIDTH]) -> Mask4 {
            Mask4(self.array(on.map(|b| f64::from_bits(if b { u64::MAX } else { 0 }))).0, self)
        }
    }

    /// Four f64 lanes of an AVX2 vector, on a CPU that has AVX2 (the token it carries; every
    /// value is made from one).
    #[derive(Debug, Clone, Copy)]
    #[repr(transparent)]
    pub(crate) struct F64x4(__m256d, Avx2);

    /// A mask of four lanes (all ones where true), from a comparison of two [`F64x4`].
    #[derive(Debug, Clone, Copy)]
    #[repr(transparent)]
    pub(crate) struct Mask4(__m256d, Avx2);

    impl F64x4 {
        /// The vector (for the integer operations of the batch's summaries, which have no
        /// lane operation).
        #[inline(always)]
        pub(crate) fn raw(self) -> __m256d {
            self.0
        }

        /// The proof this value carries.
        #[inline(always)]
        pub(crate) fn token(self) -> Avx2 {
            self.1
        }

        /// The four lanes.
        #[inline(always)]
        pub(crate) fn to_array(self) -> [Real; WIDTH] {
            // SAFETY: both are 4 f64 in the same order.
            unsafe { std::mem::transmute::<__m256d, [Real; WIDTH]>(self.0) }
        }

        /// `self` where `m`, +0 elsewhere (`vandpd`).
        #[inline(always)]
        pub(crate) fn keep(self, m: Mask4) -> F64x4 {
            // SAFETY: a register-only AVX operation, on a CPU with AVX2 (the token).
            F64x4(unsafe { _mm256_and_pd(self.0, m.0) }, self.1)
        }

        /// `self` with the sign flipped in the lanes where `on` (`vxorpd` with -0 there).
        #[inline(always)]
        pub(crate) fn negate_where(self, on: [bool; WIDTH]) -> F64x4 {
            let signs = self.1.array(on.map(|b| if b { -0.0 } else { 0.0 }));
            // SAFETY: as in `keep`.
            F64x4(unsafe { _mm256_xor_pd(self.0, signs.0) }, self.1)
        }

        /// `!(self > o)` lane by lane (true for NaN).
        #[inline(always)]
        pub(crate) fn not_gt(self, o: F64x4) -> Mask4 {
            self.cmp::<_CMP_NGT_UQ>(o)
        }

        /// `self == o` lane by lane (false for NaN).
        #[inline(always)]
        pub(crate) fn eq(self, o: F64x4) -> Mask4 {
            self.cmp::<_CMP_EQ_OQ>(o)
        }

        /// Whether each lane is NaN.
        #[inline(always)]
        pub(crate) fn is_nan(self) -> Mask4 {
            self.cmp::<_CMP_UNORD_Q>(self)
        }

        /// `if self > o { self } else { o }` lane by lane (`maxpd`: `o` when either is NaN).
        #[inline(always)]
        pub(crate) fn max(self, o: F64x4) -> F64x4 {
            // SAFETY: as in `keep`.
            F64x4(unsafe { _mm256_max_pd(self.0, o.0) }, self.1)
        }

        /// The square root of each lane (`sqrtpd`, correctly rounded as `f64::sqrt`).
        #[inline(always)]
        pub(crate) fn sqrt(self) -> F64x4 {
            // SAFETY: as in `keep`.
            F64x4(unsafe { _mm256_sqrt_pd(self.0) }, self.1)
        }

        /// Lanes rearranged (`vpermpd`): lane l of the result is lane `(SEL >> 2 l) & 3` of
        /// `self`.
        #[inline(always)]
        pub(crate) fn permute<const SEL: i32>(self) -> F64x4 {
            // SAFETY: as in `keep` (`vpermpd` is AVX2, which the token proves).
            F64x4(unsafe { _mm256_permute4x64_pd::<SEL>(self.0) }, self.1)
        }

        /// Lane l of `o` where bit l of `PICK` is set, of `self` elsewhere (`vblendpd`).
        #[inline(always)]
        pub(crate) fn blend<const PICK: i32>(self, o: F64x4) -> F64x4 {
            // SAFETY: as in `keep`.
            F64x4(unsafe { _mm256_blend_pd::<PICK>(self.0, o.0) }, self.1)
        }

        /// The 4 x 4 transpose: lane l of vector k becomes lane k of vector l.
        #[inline(always)]
        pub(crate) fn transpose(b: [F64x4; WIDTH]) -> [F64x4; WIDTH] {
            let v = b[0].1;
            // SAFETY: register-only AVX operations, on a CPU with AVX2 (the token).
            let t = unsafe {
                let t0 = _mm256_unpacklo_pd(b[0].0, b[1].0);
                let t1 = _mm256_unpackhi_pd(b[0].0, b[1].0);
                let t2 = _mm256_unpacklo_pd(b[2].0, b[3].0);
                let t3 = _mm256_unpackhi_pd(b[2].0, b[3].0);
                [
                    _mm256_permute2f128_pd::<0x20>(t0, t2),
                    _mm256_permute2f128_pd::<0x20>(t1, t3),
                    _mm256_permute2f128_pd::<0x31>(t0, t2),
                    _mm256_permute2f128_pd::<0x31>(t1, t3),
                ]
            };
            t.map(|t| F64x4(t, v))
        }
    }

    impl Mask4 {
        /// Both.
        #[inline(always)]
        pub(crate) fn and(self, o: Mask4) -> Mask4 {
            // SAFETY: a register-only AVX operation, on a CPU with AVX2 (the token).
            Mask4(unsafe { _mm256_and_pd(self.0, o.0) }, self.1)
        }

        /// Either.
        #[inline(always)]
        pub(crate) fn or(self, o: Mask4) -> Mask4 {
            // SAFETY: as in `and`.
            Mask4(unsafe { _mm256_or_pd(self.0, o.0) }, self.1)
        }

        /// `self` and not `o` (`vandnpd`).
        #[inline(always)]
        pub(crate) fn and_not(self, o: Mask4) -> Mask4 {
            // SAFETY: as in `and`.
            Mask4(unsafe { _mm256_andnot_pd(o.0, self.0) }, self.1)
        }

        /// One bit per lane, lane l's at bit l (`vmovmskpd`).
        #[inline(always)]
        pub(crate) fn bits(self) -> i32 {
            // SAFETY: as in `and`.
            unsafe { _mm256_movemask_pd(self.0) }
        }
    }

    /// `$op` of two vectors, under the proof both carry.
    macro_rules! binary {
        ($trait:ident, $fn:ident, $intrinsic:ident) => {
            impl $trait for F64x4 {
                type Output = F64x4;
                #[inline(always)]
                fn $fn(self, o: F64x4) -> F64x4 {
                    // SAFETY: a register-only AVX operation, on a CPU with AVX2 (the token).
                    F64x4(unsafe { $intrinsic(self.0, o.0) }, self.1)
                }
            }
        };
    }
    binary!(Add, add, _mm256_add_pd);
    binary!(Sub, sub, _mm256_sub_pd);
    binary!(Mul, mul, _mm256_mul_pd);
    binary!(Div, div, _mm256_div_pd);

    impl Neg for F64x4 {
        type Output = F64x4;
        #[inline(always)]
        fn neg(self) -> F64x4 {
            // SAFETY: as in `binary!`.
            F64x4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) }, self.1)
        }
    }

    impl F64x4 {
        #[inline(always)]
        fn cmp<const P: i32>(self, o: F64x4) -> Mask4 {
            // SAFETY: as in `binary!`.
            Mask4(unsafe { _mm256_cmp_pd::<P>(self.0, o.0) }, self.1)
        }
    }

    impl Lane for F64x4 {
        type Mask = Mask4;
        #[inline(always)]
        fn splat(self, v: Real) -> Self {
            // SAFETY: as in `binary!`.
            F64x4(unsafe { _mm256_set1_pd(v) }, self.1)
        }
        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: as in `binary!`.
            F64x4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) }, self.1)
        }
        #[inline(always)]
        fn lt(self, o: Self) -> Mask4 {
            self.cmp::<_CMP_LT_OQ>(o)
        }
        #[inline(always)]
        fn le(self, o: Self) -> Mask4 {
            self.cmp::<_CMP_LE_OQ>(o)
        }
        #[inline(always)]
        fn gt(self, o: Self) -> Mask4 {
            self.cmp::<_CMP_GT_OQ>(o)
        }
        #[inline(always)]
        fn ge(self, o: Self) -> Mask4 {
            self.cmp::<_CMP_GE_OQ>(o)
        }
        #[inline(always)]
        fn ne(self, o: Self) -> Mask4 {
            self.cmp::<_CMP_NEQ_UQ>(o)
        }
        #[inline(always)]
        fn all(m: Mask4) -> bool {
            // SAFETY: as in `binary!` (the mask's token).
            unsafe { _mm256_movemask_pd(m.0) == 0b1111 }
        }
        #[inline(always)]
        fn choose(m: Mask4, yes: Self, no: Self) -> Self {
            // SAFETY: as in `binary!`.
            F64x4(unsafe { _mm256_blendv_pd(no.0, yes.0, m.0) }, m.1)
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            // SAFETY: as in `binary!`.
            F64x4(unsafe { _mm256_min_pd(self.0, o.0) }, self.1)
        }
        #[inline(always)]
        fn map(self, f: impl Fn(Real) -> Real) -> Self {
            // SAFETY: both are 4 f64 in the same order.
            let a: [Real; 4] = unsafe { std::mem::transmute(self.0) };
            // SAFETY: as above.
            F64x4(unsafe { std::mem::transmute::<[Real; 4], __m256d>(a.map(f)) }, self.1)
        }
    }
}
