//! Code every dual-number type derives the same way, generated once: the compound
//! assignments from the binary operators ([`assign_via_binary`]) and the [`Real`] impl from the
//! chain rule ([`real_via_chain`]).
//!
//! [`Real`]: super::Real

/// `a op= b` as `a = a op b` for each `(Trait method op)` listed.
macro_rules! assign_via_binary {
    (@one [$($g:tt)*] $t:ty: $tr:ident $method:ident $op:tt) => {
        impl<$($g)*> std::ops::$tr for $t {
            #[inline(always)]
            fn $method(&mut self, o: Self) {
                *self = *self $op o;
            }
        }
    };
    ($g:tt $t:ty: $($tr:ident $method:ident $op:tt),+) => {
        $(assign_via_binary!(@one $g $t: $tr $method $op);)+
    };
}

/// [`super::Real`] for a dual type from its value `|d| value(d)` and its chain rule
/// `$chain(f0, f1, f2)` (`f(a)`, `f'(a)`, `f''(a)`; first-order types ignore `f2`): `from_f64`
/// (its `constant`), `re`, `sqrt`, `sin`, `cos`, `exp`, `ln`, `atan`; `$extra` holds the
/// type's own methods (`powi`, specialized overrides).
macro_rules! real_via_chain {
    ([$($g:tt)*] $t:ty, |$d:ident| $re:expr, $chain:ident, { $($extra:tt)* }) => {
        impl<$($g)*> crate::diff::real::Real for $t {
            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                Self::constant(v)
            }
            #[inline(always)]
            fn re(self) -> f64 {
                let $d = self;
                $re
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                let x = crate::diff::real::Real::re(self);
                let s = x.sqrt();
                let d1 = 0.5 / s;
                self.$chain(s, d1, -0.5 * d1 / x)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                let (s, c) = crate::diff::real::Real::re(self).sin_cos();
                self.$chain(s, c, -s)
            }
            #[inline(always)]
            fn cos(self) -> Self {
                let (s, c) = crate::diff::real::Real::re(self).sin_cos();
                self.$chain(c, -s, -c)
            }
            #[inline(always)]
            fn exp(self) -> Self {
                let e = crate::diff::real::Real::re(self).exp();
                self.$chain(e, e, e)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                let x = crate::diff::real::Real::re(self);
                let inv = 1.0 / x;
                self.$chain(x.ln(), inv, -inv * inv)
            }
            #[inline(always)]
            fn atan(self) -> Self {
                let x = crate::diff::real::Real::re(self);
                let d1 = 1.0 / (1.0 + x * x);
                self.$chain(x.atan(), d1, -2.0 * x * d1 * d1)
            }
            $($extra)*
        }
    };
}
