//! Moves kept while they pay: the pruning start's trades and splits ([`crate::prune`],
//! [`crate::split`]) each change the model, let the alternation converge, and keep the result
//! only if it lowers the squared error by more than a share `gain`:
//!
//! ```text
//! for t in 1..=tries:
//!     (s′, e′) = attempt(s)          (none: nothing left to try)
//!     if e′ ≥ (1 − gain)·e: stop     (the first move that does not pay ends the loop)
//!     (s, e) = (s′, e′)
//! ```

use crate::error::Result;
use crate::skinning::Skinning;

/// One move of a model: the model it reached and its squared error, `None` when there is no
/// move to make.
pub type Attempt<'a> = dyn FnMut(&Skinning) -> Result<Option<(Skinning, f64)>> + 'a;

/// Up to `tries` moves of `what` from `best` (squared error `error`), each made by `attempt`
/// and kept while it pays (see the module); `attempt` returns `None` when it has no move to
/// make. Each outcome is logged, after `label`. Returns the model kept and its squared error.
pub fn while_it_pays(
    label: &str,
    what: &str,
    mut best: Skinning,
    mut error: f64,
    tries: usize,
    gain: f64,
    attempt: &mut Attempt,
) -> Result<(Skinning, f64)> {
    for t in 1..=tries {
        let Some((next, e)) = attempt(&best)? else {
            log::info!("{label}{what} {t}: nothing to try; the {what}s end");
            break;
        };
        let change = if error > 0.0 { e / error - 1.0 } else { 0.0 };
        if e >= error * (1.0 - gain) {
            log::info!(
                "{label}{what} {t}: squared error {:+.2} %, not kept (needs under {:+.2} %); the \
                 {what}s end",
                100.0 * change,
                -100.0 * gain
            );
            break;
        }
        log::info!(
            "{label}{what} {t}: squared error {:+.2} %, kept",
            100.0 * change
        );
        (best, error) = (next, e);
    }
    Ok((best, error))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    #[test]
    fn moves_are_kept_until_the_first_that_does_not_pay() {
        let (_, s) = synthetic(3, 50, 3, 4, 2, false);
        // errors the attempts reach in turn: 10 → 8 (pays), 8 → 7.99 (under a 1 % gain: ends)
        let reached = [8.0, 7.99, 1.0];
        let mut tried = 0;
        let (_, e) = while_it_pays("", "move", s.clone(), 10.0, 3, 0.01, &mut |m| {
            tried += 1;
            Ok(Some((m.clone(), reached[tried - 1])))
        })
        .unwrap();
        assert_eq!((e, tried), (8.0, 2));
        // no move to make ends the loop at once, and zero tries tries none
        let (_, e) =
            while_it_pays("", "move", s.clone(), 10.0, 3, 0.01, &mut |_| Ok(None)).unwrap();
        assert_eq!(e, 10.0);
        let (_, e) = while_it_pays("", "move", s, 10.0, 0, 0.01, &mut |_| panic!("tried")).unwrap();
        assert_eq!(e, 10.0);
    }
}
