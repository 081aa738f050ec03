//! The non-linear method: L-BFGS over weights and bones together.
//!
//! Minimises the [`Objective`] f = Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² + λ Σ_i (Σ_b ŵ_ib − 1)² with argmin's
//! L-BFGS and a More–Thuente line search, stepping the solver here so that the stopping test is
//! exactly (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ ftol (argmin's own test is absolute), plus the
//! iteration cap. When a line search fails after progress, L-BFGS restarts with an empty
//! memory (rigid rotations re-centred first); a failure right after a restart ends the round.
//!
//! w ≥ 0 and Σ w = 1 hold by construction: the blend uses w = ŵ/Σŵ with ŵ = u² (see
//! [`objective`]); the penalty only keeps Σŵ near 1. L-BFGS cannot change which bones a vertex
//! uses, so the run alternates rounds of L-BFGS with [`pattern::swap_slots`]. The best model
//! seen (the start included) is returned.

pub mod objective;
pub mod pattern;

pub use objective::Objective;

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::fit::{self, IterationRecord, Phase};
use crate::options::FitOptions;
use crate::skinning::Skinning;
use argmin::core::{CostFunction, Gradient, IterState, Problem, Solver, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use std::sync::Mutex;

/// Restarts after a failed line search, at most (per round).
const MAX_RESTARTS: usize = 5;
/// Most L-BFGS iterations of one round before its slots are reconsidered.
const ROUND: u64 = 25;

/// Refines `start` with L-BFGS (see `LbfgsOptions`). Records iteration 0 (the start) and one
/// [`Phase::Lbfgs`] record per iteration, measured on the renormalised model; returns the best.
///
/// The run is a sequence of rounds, each at most [`ROUND`] iterations on a fixed slot pattern
/// and ended early by the ftol test; after each, [`pattern::swap_slots`] moves vertices to
/// better bones and the next round starts from the best model so far (new pattern, new
/// preconditioner, empty L-BFGS memory). It stops after a round that met ftol with no swap to
/// make, or at the iteration cap.
pub fn solve(
    anim: &Animation,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Skinning> {
    let first = fit::record(anim, &start, Phase::Lbfgs, 0);
    record(first);
    let mut best = (first.sq_error, start);
    let lb = &opts.lbfgs;
    let mut iteration = 0u64;
    let mut idle = 0;
    while iteration < lb.max_iterations && idle <= MAX_RESTARTS {
        let round_start = best.1.clone();
        let budget = ROUND.min(lb.max_iterations - iteration);
        let before = iteration;
        let converged = round(anim, &round_start, opts, budget, &mut |s, r| {
            iteration += 1;
            let r = IterationRecord {
                iteration: iteration as usize,
                ..r
            };
            record(r);
            if r.sq_error < best.0 {
                best = (r.sq_error, s);
            }
        })?;
        idle = if iteration == before { idle + 1 } else { 0 };
        // the swap counts (and is recorded) as one iteration
        if iteration < lb.max_iterations && pattern::swap_slots(anim, &mut best.1) > 0 {
            iteration += 1;
            let r = fit::record(anim, &best.1, Phase::Lbfgs, iteration as usize);
            record(r);
            best.0 = r.sq_error;
        } else if converged {
            break;
        }
    }
    Ok(best.1)
}

/// One round of at most `budget` iterations from `start` on its slot pattern, calling
/// `on_iterate` with each iterate's (renormalised) model and record; returns whether it ended
/// by the ftol test (or a failed line search) rather than the budget.
fn round(
    anim: &Animation,
    start: &Skinning,
    opts: &FitOptions,
    budget: u64,
    on_iterate: &mut dyn FnMut(Skinning, IterationRecord),
) -> Result<bool> {
    let mut objective = Objective::new(anim, start, opts)?;
    let mut x = objective.start_params();
    let mut done = 0u64;
    let mut restarts = 0;
    loop {
        let left = budget.saturating_sub(done);
        let mut each = |obj: &Objective, xk: &[f64]| {
            done += 1;
            let s = obj.skinning(xk, &start.weights);
            let r = fit::record(anim, &s, Phase::Lbfgs, 0);
            on_iterate(s, r);
        };
        let end = run_segment(
            &objective,
            &mut x,
            opts.lbfgs.ftol,
            opts.lbfgs.memory,
            left,
            &mut each,
        )?;
        match end {
            SegmentEnd::LineSearchFailed { progressed: true } if restarts < MAX_RESTARTS => {
                restarts += 1;
                objective.recentre(&mut x);
            }
            SegmentEnd::Budget => return Ok(false),
            _ => return Ok(true),
        }
    }
}

/// Why one L-BFGS run (between restarts) stopped.
enum SegmentEnd {
    /// The relative decrease fell to ftol or the gradient vanished.
    Done,
    /// The budget ran out.
    Budget,
    /// The line search found no acceptable step; `progressed` says whether any iteration of
    /// this segment succeeded before.
    LineSearchFailed { progressed: bool },
}

/// Runs L-BFGS from `x` (updated to every accepted iterate) for at most `budget` iterations,
/// calling `on_iterate` after each.
fn run_segment(
    objective: &Objective,
    x: &mut Vec<f64>,
    ftol: f64,
    memory: usize,
    budget: u64,
    on_iterate: &mut dyn FnMut(&Objective, &[f64]),
) -> Result<SegmentEnd> {
    let fail = |e: argmin::core::Error| Error::Solver(format!("L-BFGS: {e}"));
    if budget == 0 {
        return Ok(SegmentEnd::Budget);
    }
    let line_search = MoreThuenteLineSearch::new()
        .with_bounds(1e-20, 1e20)
        .map_err(fail)?;
    let mut solver = LBFGS::new(line_search, memory.max(1));
    let mut problem = Problem::new(Cached::new(objective));
    let (mut state, _) = solver
        .init(&mut problem, IterState::new().param(x.clone()))
        .map_err(fail)?;
    let mut f = state.get_cost();
    for done in 0..budget {
        if !state
            .get_gradient()
            .is_some_and(|g| g.iter().any(|&v| v != 0.0))
        {
            return Ok(SegmentEnd::Done);
        }
        let (next, _) = solver.next_iter(&mut problem, state).map_err(fail)?;
        state = next;
        if state.terminated() {
            return Ok(SegmentEnd::LineSearchFailed {
                progressed: done > 0,
            });
        }
        state.increment_iter();
        let f_next = state.get_cost();
        if let Some(p) = state.get_param() {
            x.clone_from(p);
        }
        on_iterate(objective, x);
        // the stopping test of the brief: relative decrease of f over one iteration
        if (f - f_next) / f.abs().max(f_next.abs()).max(1.0) <= ftol {
            return Ok(SegmentEnd::Done);
        }
        f = f_next;
    }
    Ok(SegmentEnd::Budget)
}

/// The objective as argmin sees it. The line search asks for f and then ∇f at the same point,
/// and L-BFGS asks for ∇f once more at the accepted one: both come from one evaluation, kept
/// for the last point.
struct Cached<'o, 'a> {
    objective: &'o Objective<'a>,
    /// (x, f(x), ∇f(x)) of the last evaluation.
    last: Mutex<Option<Evaluation>>,
}

type Evaluation = (Vec<f64>, f64, Vec<f64>);

impl<'o, 'a> Cached<'o, 'a> {
    fn new(objective: &'o Objective<'a>) -> Self {
        Self {
            objective,
            last: Mutex::new(None),
        }
    }

    fn eval<T>(&self, x: &[f64], pick: impl Fn(f64, &Vec<f64>) -> T) -> T {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((lx, f, g)) = last.as_ref() {
            if lx.as_slice() == x {
                return pick(*f, g);
            }
        }
        let (f, g) = self.objective.cost_and_gradient(x);
        let out = pick(f, &g);
        *last = Some((x.to_vec(), f, g));
        out
    }
}

impl CostFunction for Cached<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(x, |f, _| f))
    }
}

impl Gradient for Cached<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(x, |_, g| g.clone()))
    }
}

#[cfg(test)]
mod tests;
