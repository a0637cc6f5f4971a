//! System parameters declared once: the [`Params`] trait that `#[derive(Params)]`
//! ([`triboflow_params_derive`], re-exported as [`crate::Params`]) implements from the fields of
//! a parameter struct, with the documentation of each parameter ([`ParamDoc`]) and the range
//! checks.
//!
//! Per field: a `///` doc comment (the parameter's doc) and `#[param(unit = "...")]` ("-" if
//! dimensionless), with optionally `default = EXPR` (else the type's `Default`) and a range:
//! `min = EXPR` (>=), `above = EXPR` (>), `max = EXPR` (<=), `below = EXPR` (<), at most one
//! lower and one upper bound, or `finite`. A floating-point value with a range must also be
//! finite; on an `Option` the range applies to the value in `Some`.
//!
//! ```
//! use serde::{Deserialize, Serialize};
//! use triboflow_systems::params::{ParamDoc, Params};
//!
//! #[derive(Clone, Debug, Serialize, Deserialize, triboflow_systems::Params)]
//! #[serde(default, deny_unknown_fields)]
//! pub struct Drop {
//!     /// Drop radius.
//!     #[param(unit = "m", default = 1e-3, above = 0.0)]
//!     pub radius: f64,
//!     /// Fraction of the drops that evaporate; `None`: none.
//!     #[param(unit = "-", min = 0.0, max = 1.0)]
//!     pub evaporating: Option<f64>,
//! }
//!
//! assert_eq!(Drop::default().radius, 1e-3);
//! assert_eq!(
//!     Drop::PARAMS[0],
//!     ParamDoc { name: "radius", unit: "m", doc: "Drop radius.", default: "1e-3", range: "> 0" }
//! );
//! assert_eq!(Drop::PARAMS[1].range, "[0, 1]");
//! let bad = Drop { radius: 1e-3, evaporating: Some(2.0) };
//! assert_eq!(bad.check_ranges(), Err("evaporating must be in [0, 1], got 2.0".into()));
//! ```
//!
//! A field without a doc comment or without a unit does not compile:
//!
//! ```compile_fail
//! #[derive(triboflow_systems::Params)]
//! struct NoDoc {
//!     #[param(unit = "m")]
//!     radius: f64,
//! }
//! ```
//!
//! ```compile_fail
//! #[derive(triboflow_systems::Params)]
//! struct NoUnit {
//!     /// Drop radius.
//!     radius: f64,
//! }
//! ```

use std::fmt::Debug;
use std::ops::Bound;

/// Documentation of one parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamDoc {
    /// Name in scenario files (the serde field name).
    pub name: &'static str,
    /// Unit; "-" for a dimensionless parameter.
    pub unit: &'static str,
    /// Meaning (the field's doc comment).
    pub doc: &'static str,
    /// Source text of the default expression, without the `Type::` before an enum variant (as a
    /// scenario writes it); empty when the field takes its type's `Default`.
    pub default: &'static str,
    /// Accepted values, e.g. `> 0`, `>= 1`, `[0, 1]`, `(0, 1)`, `finite`; empty: any.
    pub range: &'static str,
}

/// A parameter struct: its defaults (`Default`), the documentation of its fields and their range
/// checks. Implemented by `#[derive(Params)]`.
pub trait Params: Default {
    /// One entry per field, in declaration order.
    const PARAMS: &'static [ParamDoc];
    /// Checks every field that declares a range; the message names the parameter, the range and
    /// the value given.
    fn check_ranges(&self) -> Result<(), String>;
}

/// A value a range can be checked on.
pub trait RangeValue: Copy + PartialOrd + Debug {
    /// Not NaN nor infinite (always true for integers).
    fn is_finite_value(self) -> bool;
}

macro_rules! range_value {
    (float: $($t:ty),*; int: $($i:ty),*) => {
        $(impl RangeValue for $t {
            fn is_finite_value(self) -> bool {
                self.is_finite()
            }
        })*
        $(impl RangeValue for $i {
            fn is_finite_value(self) -> bool {
                true
            }
        })*
    };
}

range_value!(float: f32, f64; int: u8, u16, u32, u64, usize, i8, i16, i32, i64, isize);

/// The check behind [`Params::check_ranges`] for one value: finite and within `lower`..`upper`;
/// else "`name` must be `range` [`unit`], got `value`" (the value as `{:?}` prints it, 2.6e-7
/// rather than 0.00000026; one-sided ranges say "finite and" for a
/// non-finite value; the unit is left out when it is "-").
pub fn check_range<T: RangeValue>(
    name: &str,
    unit: &str,
    value: T,
    lower: Bound<T>,
    upper: Bound<T>,
    range: &str,
) -> Result<(), String> {
    let above = match lower {
        Bound::Included(lo) => value >= lo,
        Bound::Excluded(lo) => value > lo,
        Bound::Unbounded => true,
    };
    let below = match upper {
        Bound::Included(hi) => value <= hi,
        Bound::Excluded(hi) => value < hi,
        Bound::Unbounded => true,
    };
    if above && below && value.is_finite_value() {
        return Ok(());
    }
    let two_sided = !matches!(lower, Bound::Unbounded) && !matches!(upper, Bound::Unbounded);
    let expected = if two_sided {
        format!("in {range}")
    } else if value.is_finite_value() || range == "finite" {
        range.to_string()
    } else {
        format!("finite and {range}")
    };
    let unit = if unit == "-" {
        String::new()
    } else {
        format!(" [{unit}]")
    };
    Err(format!("{name} must be {expected}{unit}, got {value:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_parameter_range_and_value() {
        let check = |v: f64, lo, hi, range| check_range("x", "m", v, lo, hi, range);
        assert_eq!(
            check(0.5, Bound::Excluded(0.0), Bound::Unbounded, "> 0"),
            Ok(())
        );
        assert_eq!(
            check(0.0, Bound::Excluded(0.0), Bound::Unbounded, "> 0"),
            Err("x must be > 0 [m], got 0.0".into())
        );
        assert_eq!(
            check(f64::INFINITY, Bound::Excluded(0.0), Bound::Unbounded, "> 0"),
            Err("x must be finite and > 0 [m], got inf".into())
        );
        assert_eq!(
            check(
                f64::NAN,
                Bound::Excluded(0.0),
                Bound::Included(1.0),
                "(0, 1]"
            ),
            Err("x must be in (0, 1] [m], got NaN".into())
        );
        assert_eq!(
            check(f64::NAN, Bound::Unbounded, Bound::Unbounded, "finite"),
            Err("x must be finite [m], got NaN".into())
        );
        assert_eq!(
            check_range("n", "-", 0u64, Bound::Included(1), Bound::Unbounded, ">= 1"),
            Err("n must be >= 1, got 0".into())
        );
    }
}
