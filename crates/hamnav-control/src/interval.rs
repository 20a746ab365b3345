//! Rigorous enclosures for the held-input bound of the quadrotor's cascade certificate
//! (`docs/held-input.md`, section 3): closed intervals `[lo, hi]` with outward rounding, and
//! forward-mode derivatives over them (`Dual`: a value and a time derivative, each an
//! interval), so that evaluating a function `phi` on a box of states `X` with a box `X'` of
//! their rates gives an interval that contains `d/dt phi(x(t))` for every `x(t)` in `X` with
//! `x'(t)` in `X'` (the interval extension of the chain rule).
//!
//! Every operation rounds its result to nearest and then widens it by one ulp on each side
//! (`next_down` / `next_up`), which contains the exact result because `+ - * /` and `sqrt`
//! are correctly rounded in IEEE 754. A division by an interval that contains 0, or any NaN,
//! gives the whole line, so an enclosure can be useless but never wrong.
//!
//! [`Num`] lets one generic function run on `f64` (to check it against the real law), on
//! [`Interval`] and on [`Dual`].

use std::ops::{Add, Div, Mul, Neg, Sub};

use nalgebra::{Matrix3, Vector3};

/// A closed interval `[lo, hi]` of real numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Interval {
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

/// The whole real line.
pub(crate) const ENTIRE: Interval = Interval { lo: f64::NEG_INFINITY, hi: f64::INFINITY };

impl Interval {
    /// The point `x`.
    pub(crate) fn point(x: f64) -> Self {
        if x.is_nan() { ENTIRE } else { Self { lo: x, hi: x } }
    }

    /// `[x - r, x + r]` for `r >= 0`, widened outwards.
    pub(crate) fn around(x: f64, r: f64) -> Self {
        Self::outward(x - r, x + r)
    }

    /// `[a, b]` widened by one ulp on each side; the whole line when either is NaN.
    fn outward(a: f64, b: f64) -> Self {
        if a.is_nan() || b.is_nan() { ENTIRE } else { Self { lo: a.next_down(), hi: b.next_up() } }
    }

    /// `sup |x|` over the interval.
    pub(crate) fn mag(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// `inf |x|` over the interval (0 when it contains 0).
    pub(crate) fn mig(self) -> f64 {
        if self.lo > 0.0 {
            self.lo
        } else if self.hi < 0.0 {
            -self.hi
        } else {
            0.0
        }
    }

    /// The intersection with `[lo, hi]` (the interval itself when they do not meet, which
    /// cannot happen for a correct enclosure of a quantity known to lie in `[lo, hi]`).
    pub(crate) fn clamp(self, lo: f64, hi: f64) -> Self {
        let c = Self { lo: self.lo.max(lo), hi: self.hi.min(hi) };
        if c.lo <= c.hi { c } else { self }
    }

    /// Whether `x` lies in the interval.
    #[cfg(test)]
    pub(crate) fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

impl Add for Interval {
    type Output = Self;
    fn add(self, b: Self) -> Self {
        Self::outward(self.lo + b.lo, self.hi + b.hi)
    }
}

impl Sub for Interval {
    type Output = Self;
    fn sub(self, b: Self) -> Self {
        Self::outward(self.lo - b.hi, self.hi - b.lo)
    }
}

impl Neg for Interval {
    type Output = Self;
    fn neg(self) -> Self {
        Self { lo: -self.hi, hi: -self.lo }
    }
}

impl Mul for Interval {
    type Output = Self;
    fn mul(self, b: Self) -> Self {
        let p = [self.lo * b.lo, self.lo * b.hi, self.hi * b.lo, self.hi * b.hi];
        if p.iter().any(|x| x.is_nan()) {
            return ENTIRE;
        }
        Self::outward(
            p.iter().copied().fold(f64::INFINITY, f64::min),
            p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    }
}

impl Div for Interval {
    type Output = Self;
    fn div(self, b: Self) -> Self {
        if b.lo <= 0.0 && b.hi >= 0.0 {
            return ENTIRE;
        }
        let p = [self.lo / b.lo, self.lo / b.hi, self.hi / b.lo, self.hi / b.hi];
        if p.iter().any(|x| x.is_nan()) {
            return ENTIRE;
        }
        Self::outward(
            p.iter().copied().fold(f64::INFINITY, f64::min),
            p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    }
}

/// A value and its time derivative, each enclosed in an interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Dual {
    /// The value.
    pub(crate) v: Interval,
    /// Its time derivative.
    pub(crate) d: Interval,
}

impl Dual {
    /// A variable in the box `v` moving at a rate in the box `d`.
    pub(crate) fn new(v: Interval, d: Interval) -> Self {
        Self { v, d }
    }
}

impl Add for Dual {
    type Output = Self;
    fn add(self, b: Self) -> Self {
        Self { v: self.v + b.v, d: self.d + b.d }
    }
}

impl Sub for Dual {
    type Output = Self;
    fn sub(self, b: Self) -> Self {
        Self { v: self.v - b.v, d: self.d - b.d }
    }
}

impl Neg for Dual {
    type Output = Self;
    fn neg(self) -> Self {
        Self { v: -self.v, d: -self.d }
    }
}

impl Mul for Dual {
    type Output = Self;
    fn mul(self, b: Self) -> Self {
        Self { v: self.v * b.v, d: self.d * b.v + self.v * b.d }
    }
}

impl Div for Dual {
    type Output = Self;
    fn div(self, b: Self) -> Self {
        // (a / b)' = (a' - (a / b) b') / b, with an enclosure of a / b in place of a / b.
        let q = self.v / b.v;
        Self { v: q, d: (self.d - q * b.d) / b.v }
    }
}

/// The arithmetic the generic law of `held.rs` needs.
pub(crate) trait Num:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// The constant `x`.
    fn cst(x: f64) -> Self;
    /// The square root (of a non-negative quantity).
    fn sqrt(self) -> Self;
    /// The square (tighter than `x * x` for an interval around 0).
    fn sqr(self) -> Self {
        self * self
    }
}

impl Num for f64 {
    fn cst(x: f64) -> Self {
        x
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

impl Num for Interval {
    fn cst(x: f64) -> Self {
        Self::point(x)
    }
    fn sqrt(self) -> Self {
        if self.hi.is_nan() || self.hi < 0.0 {
            return ENTIRE;
        }
        // A square root is of a quantity known to be >= 0 (a sum of squares); an enclosure
        // that dips below 0 does so by rounding.
        let lo = self.lo.max(0.0).sqrt().next_down().max(0.0);
        Self { lo, hi: self.hi.sqrt().next_up() }
    }
    fn sqr(self) -> Self {
        let (a, b) = (self.mig(), self.mag());
        Self::outward(a * a, b * b).clamp(0.0, f64::INFINITY)
    }
}

impl Num for Dual {
    fn cst(x: f64) -> Self {
        Self { v: Interval::point(x), d: Interval::point(0.0) }
    }
    fn sqrt(self) -> Self {
        let r = Num::sqrt(self.v);
        Self { v: r, d: self.d / (Interval::point(2.0) * r) }
    }
    fn sqr(self) -> Self {
        Self { v: Num::sqr(self.v), d: Interval::point(2.0) * self.v * self.d }
    }
}

/// A 3-vector over a [`Num`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct V3<T>(pub(crate) [T; 3]);

impl<T: Num> V3<T> {
    /// The constant vector `v`.
    pub(crate) fn cst(v: &Vector3<f64>) -> Self {
        Self([T::cst(v.x), T::cst(v.y), T::cst(v.z)])
    }

    /// `a . b`.
    pub(crate) fn dot(self, b: Self) -> T {
        self.0[0] * b.0[0] + self.0[1] * b.0[1] + self.0[2] * b.0[2]
    }

    /// `a x b`.
    pub(crate) fn cross(self, b: Self) -> Self {
        let (a, b) = (self.0, b.0);
        Self([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    }

    /// `|a|`.
    pub(crate) fn norm(self) -> T {
        (self.0[0].sqr() + self.0[1].sqr() + self.0[2].sqr()).sqrt()
    }

    /// `a s`.
    pub(crate) fn scale(self, s: T) -> Self {
        Self([self.0[0] * s, self.0[1] * s, self.0[2] * s])
    }

    /// `K a` for a constant matrix `K`.
    pub(crate) fn left_mul(k: &Matrix3<f64>, a: Self) -> Self {
        let row =
            |i: usize| T::cst(k[(i, 0)]) * a.0[0] + T::cst(k[(i, 1)]) * a.0[1] + T::cst(k[(i, 2)]) * a.0[2];
        Self([row(0), row(1), row(2)])
    }
}

impl<T: Num> Add for V3<T> {
    type Output = Self;
    fn add(self, b: Self) -> Self {
        Self([self.0[0] + b.0[0], self.0[1] + b.0[1], self.0[2] + b.0[2]])
    }
}

impl<T: Num> Sub for V3<T> {
    type Output = Self;
    fn sub(self, b: Self) -> Self {
        Self([self.0[0] - b.0[0], self.0[1] - b.0[1], self.0[2] - b.0[2]])
    }
}

impl<T: Num> Neg for V3<T> {
    type Output = Self;
    fn neg(self) -> Self {
        Self([-self.0[0], -self.0[1], -self.0[2]])
    }
}

/// A 3 x 3 matrix over a [`Num`], by columns.
pub(crate) type M3<T> = [V3<T>; 3];

/// `A v` for `A` given by its columns.
pub(crate) fn mat_vec<T: Num>(a: &M3<T>, v: V3<T>) -> V3<T> {
    a[0].scale(v.0[0]) + a[1].scale(v.0[1]) + a[2].scale(v.0[2])
}

/// `A^T v`.
pub(crate) fn mat_tr_vec<T: Num>(a: &M3<T>, v: V3<T>) -> V3<T> {
    V3([a[0].dot(v), a[1].dot(v), a[2].dot(v)])
}

/// `vee((A^T B - B^T A) / 2)`, the vee of the skew part of `A^T B` (as `hamnav_lie::vee`):
/// `(A^T B)_ij = a_i . b_j`.
pub(crate) fn vee_tr_mul<T: Num>(a: &M3<T>, b: &M3<T>) -> V3<T> {
    let h = T::cst(0.5);
    V3([
        (a[2].dot(b[1]) - a[1].dot(b[2])) * h,
        (a[0].dot(b[2]) - a[2].dot(b[0])) * h,
        (a[1].dot(b[0]) - a[0].dot(b[1])) * h,
    ])
}

/// The largest magnitude of each component, as a vector norm: `sup |v|` over the box.
pub(crate) fn mag_norm(v: &V3<Interval>) -> f64 {
    (v.0[0].mag().powi(2) + v.0[1].mag().powi(2) + v.0[2].mag().powi(2)).sqrt().next_up()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operations_contain_the_exact_results() {
        let a = Interval { lo: 0.1, hi: 0.3 };
        let b = Interval { lo: -0.2, hi: 0.7 };
        let c = Interval { lo: 1.5, hi: 2.0 };
        for &x in &[0.1, 0.17, 0.3] {
            for &y in &[-0.2, 0.0, 0.45, 0.7] {
                assert!((a + b).contains(x + y) && (a - b).contains(x - y) && (a * b).contains(x * y));
            }
            for &z in &[1.5, 1.7, 2.0] {
                assert!((a / c).contains(x / z) && Num::sqrt(c).contains(z.sqrt()));
            }
        }
        // Division by an interval around 0 is the whole line; squares are non-negative.
        assert_eq!(a / b, ENTIRE);
        assert!(Num::sqr(b).lo >= 0.0 && Num::sqr(b).contains(0.49) && Num::sqr(b).contains(0.0));
        // 0.1 + 0.2 is not 0.3 in floating point; the enclosure contains both.
        let s = Interval::point(0.1) + Interval::point(0.2);
        assert!(s.contains(0.3) && s.contains(0.1 + 0.2));
    }

    /// The derivative part of a dual evaluation encloses the derivative along a curve.
    #[test]
    fn dual_encloses_the_derivative_along_a_curve() {
        // phi(x, y) = sqrt(x^2 + y^2) / (1 + x y) along x = 1 + t, y = 2 - 3 t at t = 0.
        let phi = |x: Dual, y: Dual| (x.sqr() + y.sqr()).sqrt() / (Dual::cst(1.0) + x * y);
        let at = |v: f64, d: f64| Dual::new(Interval::point(v), Interval::point(d));
        let out = phi(at(1.0, 1.0), at(2.0, -3.0));
        let f = |t: f64| {
            let (x, y) = (1.0 + t, 2.0 - 3.0 * t);
            (x * x + y * y).sqrt() / (1.0 + x * y)
        };
        let h = 1e-6;
        let numerical = (f(h) - f(-h)) / (2.0 * h);
        assert!(out.v.contains(f(0.0)));
        assert!(
            (out.d.lo - numerical).abs() < 1e-8 && (out.d.hi - numerical).abs() < 1e-8,
            "{out:?} {numerical}"
        );
        // Over a box of states and rates, the derivative at every sampled point is inside.
        let boxed = phi(
            Dual::new(Interval::around(1.0, 0.01), Interval::around(1.0, 0.1)),
            Dual::new(Interval::around(2.0, 0.01), Interval::around(-3.0, 0.1)),
        );
        for i in 0..=4 {
            for j in 0..=4 {
                let (x, y) = (0.99 + 0.005 * f64::from(i), 1.99 + 0.005 * f64::from(j));
                let (dx, dy) = (0.9 + 0.05 * f64::from(j), -3.1 + 0.05 * f64::from(i));
                let g = |s: f64| {
                    let (a, b) = (x + dx * s, y + dy * s);
                    (a * a + b * b).sqrt() / (1.0 + a * b)
                };
                let d = (g(h) - g(-h)) / (2.0 * h);
                assert!(boxed.d.contains(d), "{boxed:?} does not contain {d}");
            }
        }
    }
}
