//! Error bounds as the command line takes them: `0.5mm`, `2cm`, `0.001m`, a plain number (model
//! units), `0.1%` or `1‰` (of the rest pose's bounding-box diagonal).
//!
//! glTF's unit is the metre, so `mm`, `cm` and `m` read a glTF model's units as metres; a point
//! cache or OBJ sequence has no declared unit, and the same suffixes assume metres there too.

use skinfit_core::Bound;
use std::fmt;

/// A bound as given on the command line, with its text (for messages).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBound {
    pub bound: Bound,
    pub text: String,
}

impl fmt::Display for ErrorBound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// Suffixes and what one of them is worth: in metres (absolute) or as a share of the diagonal.
const UNITS: [(&str, f64, bool); 5] = [
    ("mm", 1e-3, false),
    ("cm", 1e-2, false),
    ("m", 1.0, false),
    ("%", 1e-2, true),
    ("‰", 1e-3, true),
];

/// Parses one bound; the error names the value and says what is accepted.
pub fn parse_bound(text: &str) -> Result<ErrorBound, String> {
    let t = text.trim();
    let (number, scale, relative) = UNITS
        .iter()
        .find_map(|&(suffix, scale, rel)| t.strip_suffix(suffix).map(|n| (n, scale, rel)))
        .unwrap_or((t, 1.0, false));
    let number = number.trim_end();
    let accepted = "a positive number in model units, or one followed by mm, cm, m, % or ‰";
    if number.is_empty() {
        return Err(format!("`{text}` has no number: expected {accepted}"));
    }
    let value: f64 = number.parse().map_err(|_| {
        let unit = number.trim_start_matches(|c: char| c.is_ascii_digit() || ".+-eE".contains(c));
        if !unit.is_empty() && number.len() > unit.len() {
            format!(
                "`{text}`: unknown unit `{unit}{}`: expected {accepted}",
                &t[number.len()..]
            )
        } else {
            format!("`{text}` is not a number: expected {accepted}")
        }
    })?;
    if !(value.is_finite() && value > 0.0) {
        return Err(format!("`{text}` must be greater than 0 and finite"));
    }
    let value = value * scale;
    Ok(ErrorBound {
        bound: Bound { value, relative },
        text: t.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(text: &str) -> Bound {
        parse_bound(text)
            .unwrap_or_else(|e| panic!("{text}: {e}"))
            .bound
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-15 * b.abs()
    }

    #[test]
    fn every_suffix_has_its_value() {
        for (text, value, relative) in [
            ("0.5mm", 5e-4, false),
            ("2cm", 0.02, false),
            ("0.001m", 0.001, false),
            ("0.25", 0.25, false),
            ("3e-3", 3e-3, false),
            ("0.1%", 1e-3, true),
            ("1‰", 1e-3, true),
            (" 4 mm ", 4e-3, false),
            ("1.5 %", 0.015, true),
        ] {
            let b = ok(text);
            assert!(close(b.value, value), "{text}: {b:?}");
            assert_eq!(b.relative, relative, "{text}");
        }
        assert_eq!(parse_bound("2cm").unwrap().to_string(), "2cm");
    }

    #[test]
    fn bad_values_are_named_in_the_error() {
        for (text, says) in [
            ("", "has no number"),
            ("mm", "has no number"),
            ("%", "has no number"),
            ("abc", "is not a number"),
            ("5ft", "unknown unit `ft`"),
            ("2km", "unknown unit `km`"),
            ("0", "greater than 0"),
            ("-1mm", "greater than 0"),
            ("0%", "greater than 0"),
            ("inf", "greater than 0"),
            ("NaN", "greater than 0"),
            ("1..2mm", "is not a number"),
        ] {
            let e = parse_bound(text).expect_err(text);
            assert!(e.contains(&format!("`{text}`")), "{text}: {e}");
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
