//! The non-linear method: L-BFGS over weights and bones together.
//!
//! Minimises the [`Objective`] f = Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² + λ Σ_i (Σ_b ŵ_ib − 1)² with argmin's
//! L-BFGS and a More–Thuente line search, stepping the solver here so that the stopping test is
//! exactly (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ ftol (argmin's own test is absolute), plus the
//! iteration cap. When a line search fails after progress, L-BFGS restarts with an empty
//! memory (rigid rotations re-centred first); a failure right after a restart ends the round.
//!
//! w ≥ 0 and Σ w = 1 hold by construction: the blend uses w = ŵ/Σŵ with ŵ = u² (see
//! [`blend`]); the penalty only keeps Σŵ near 1. L-BFGS cannot change which bones a vertex
//! uses, so the run alternates rounds of L-BFGS with [`pattern::swap_slots`]. The best model
//! seen (the start included) is returned.
//!
//! The rounds work on any [`Refinable`] model: free bones (a [`Skinning`], its objective
//! [`Objective`]) or a rig ([`crate::skeleton::rig`]).

pub mod blend;
pub mod objective;
pub mod pattern;

pub use objective::{Evaluation, Objective};

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::options::FitOptions;
use crate::record::{self, IterationRecord, Phase, Stop};
use crate::skinning::Skinning;
use argmin::core::{CostFunction, Gradient, IterState, Problem, Solver, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use std::sync::Mutex;

/// Restarts after a failed line search, at most (per round).
const MAX_RESTARTS: usize = 5;
/// Most L-BFGS iterations of one round before its slots are reconsidered.
const ROUND: u64 = 25;

/// An objective L-BFGS minimises over one flat (scaled) parameter vector x.
pub trait Smooth {
    /// x at the start.
    fn start_params(&self) -> Vec<f64>;
    /// f(x) in its two parts and ∇f(x), deterministic for any thread count.
    fn evaluate(&self, x: &[f64]) -> Evaluation;
    /// Folds rotation increments into the objective's base rotations and zeroes them in x
    /// (the model x encodes is unchanged).
    fn recentre(&mut self, x: &mut [f64]);
}

/// A model that rounds of L-BFGS refine: it builds its objective (on a fixed slot pattern)
/// and is rebuilt from any point of it.
pub trait Refinable: Clone {
    type Objective<'a>: Smooth;
    /// The objective around this model.
    fn objective<'a>(&self, anim: &'a Animation, opts: &FitOptions) -> Result<Self::Objective<'a>>;
    /// The model x encodes, for `objective` built from `self`.
    fn at(&self, objective: &Self::Objective<'_>, x: &[f64]) -> Self;
    /// Its skinning (what is measured and what the slot swaps change).
    fn skinning(&self) -> &Skinning;
    fn skinning_mut(&mut self) -> &mut Skinning;
}

impl Refinable for Skinning {
    type Objective<'a> = Objective<'a>;
    fn objective<'a>(&self, anim: &'a Animation, opts: &FitOptions) -> Result<Objective<'a>> {
        Objective::new(anim, self, opts)
    }
    fn at(&self, objective: &Objective<'_>, x: &[f64]) -> Self {
        objective.skinning(x, &self.weights)
    }
    fn skinning(&self) -> &Skinning {
        self
    }
    fn skinning_mut(&mut self) -> &mut Skinning {
        self
    }
}

impl Smooth for Objective<'_> {
    fn start_params(&self) -> Vec<f64> {
        Objective::start_params(self)
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        Objective::evaluate(self, x)
    }
    fn recentre(&mut self, x: &mut [f64]) {
        Objective::recentre(self, x)
    }
}

/// Refines `start` with L-BFGS (see `LbfgsOptions`). Records iteration 0 (the start) and one
/// [`Phase::Lbfgs`] record per iteration, measured on the renormalised model; returns the best.
///
/// The run is a sequence of rounds on a fixed slot pattern, each ended by the ftol test (or,
/// while the swaps still matter, after [`ROUND`] iterations); before each,
/// [`pattern::swap_slots`] moves vertices to better bones and the round starts from the best
/// model so far (new pattern, new preconditioner, empty L-BFGS memory). It stops after a round
/// that met ftol when the swaps that follow lower the error by no more than ftol either, or at
/// the iteration cap (or when the line search keeps failing); says which.
pub fn solve(
    anim: &Animation,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, Stop)> {
    refine(anim, start, opts, Phase::Lbfgs, record)
}

/// [`solve`] for any [`Refinable`] model, its records marked `phase`.
pub fn refine<M: Refinable>(
    anim: &Animation,
    start: M,
    opts: &FitOptions,
    phase: Phase,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(M, Stop)> {
    let first = record::record(anim, start.skinning(), phase, 0);
    record(first);
    let mut best = (first.sq_error, start);
    let lb = &opts.lbfgs;
    let mut iteration = 0u64;
    let mut idle = 0;
    let mut converged = false;
    loop {
        // The swap counts (and is recorded) as one iteration. It is "settled" when it lowers
        // the error by no more than ftol (the same relative test): the next round then runs
        // L-BFGS to its own ftol test, and a settled swap after a converged round ends the run.
        let mut settled = true;
        if iteration < lb.max_iterations && pattern::swap_slots(anim, best.1.skinning_mut()) > 0 {
            iteration += 1;
            let r = record::record(anim, best.1.skinning(), phase, iteration as usize);
            let decrease = relative_decrease(best.0, r.sq_error);
            record(IterationRecord {
                decrease: Some(decrease),
                ..r
            });
            settled = decrease <= lb.ftol;
            best.0 = r.sq_error;
        }
        let stop = if converged && settled {
            Some(Stop::Converged)
        } else if iteration >= lb.max_iterations {
            Some(Stop::IterationCap)
        } else if idle > MAX_RESTARTS {
            Some(Stop::NoProgress)
        } else {
            None
        };
        if let Some(stop) = stop {
            return Ok((best.1, stop));
        }
        let round_start = best.1.clone();
        let left = lb.max_iterations - iteration;
        let budget = if settled { left } else { ROUND.min(left) };
        let before = iteration;
        converged = round(anim, &round_start, opts, phase, budget, &mut |r, model| {
            iteration += 1;
            let r = IterationRecord {
                iteration: iteration as usize,
                ..r
            };
            record(r);
            if r.sq_error < best.0 {
                best = (r.sq_error, model());
            }
        })?;
        idle = if iteration == before { idle + 1 } else { 0 };
    }
}

/// The relative decrease of the stopping test, (a − b)/max(|a|, |b|, 1).
fn relative_decrease(a: f64, b: f64) -> f64 {
    (a - b) / a.abs().max(b.abs()).max(1.0)
}

/// One round of at most `budget` iterations from `start` on its slot pattern, calling
/// `on_iterate` with each iterate's record and a builder of its (renormalised) model; returns
/// whether it ended by the ftol test (or a failed line search) rather than the budget.
///
/// The record's squared error is f's data term at the iterate: the error of the model x
/// encodes, to rounding (the model's weights are renormalised once more).
fn round<M: Refinable>(
    anim: &Animation,
    start: &M,
    opts: &FitOptions,
    phase: Phase,
    budget: u64,
    on_iterate: &mut dyn FnMut(IterationRecord, &dyn Fn() -> M),
) -> Result<bool> {
    let mut objective = start.objective(anim, opts)?;
    let mut x = objective.start_params();
    let mut done = 0u64;
    let mut restarts = 0;
    loop {
        let left = budget.saturating_sub(done);
        let mut each = |obj: &M::Objective<'_>, xk: &[f64], step: Step| {
            done += 1;
            let r = IterationRecord {
                objective: Some(step.f),
                decrease: Some(step.decrease),
                ..IterationRecord::new(anim, step.data, phase, 0)
            };
            on_iterate(r, &|| start.at(obj, xk));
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

/// What one L-BFGS iteration reached.
struct Step {
    /// f at the new iterate, and its data term (the squared error).
    f: f64,
    data: f64,
    /// (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1).
    decrease: f64,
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
fn run_segment<O: Smooth>(
    objective: &O,
    x: &mut Vec<f64>,
    ftol: f64,
    memory: usize,
    budget: u64,
    on_iterate: &mut dyn FnMut(&O, &[f64], Step),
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
        if let Some(p) = state.get_param() {
            x.clone_from(p);
        }
        let (f_next, data) = match &problem.problem {
            Some(cached) => cached.eval(x, |e| (e.cost(), e.data)),
            None => (state.get_cost(), objective.evaluate(x).data),
        };
        // the stopping test: relative decrease of f over one iteration (ftol)
        let decrease = relative_decrease(f, f_next);
        on_iterate(
            objective,
            x,
            Step {
                f: f_next,
                data,
                decrease,
            },
        );
        if decrease <= ftol {
            return Ok(SegmentEnd::Done);
        }
        f = f_next;
    }
    Ok(SegmentEnd::Budget)
}

/// The objective as argmin sees it. The line search asks for f and then ∇f at the same point,
/// and L-BFGS asks for ∇f once more at the accepted one: both come from one evaluation, kept
/// for the last point.
struct Cached<'o, O> {
    objective: &'o O,
    /// x and f, ∇f at x of the last evaluation.
    last: Mutex<Option<(Vec<f64>, Evaluation)>>,
}

impl<'o, O: Smooth> Cached<'o, O> {
    fn new(objective: &'o O) -> Self {
        Self {
            objective,
            last: Mutex::new(None),
        }
    }

    fn eval<T>(&self, x: &[f64], pick: impl Fn(&Evaluation) -> T) -> T {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((lx, e)) = last.as_ref() {
            if lx.as_slice() == x {
                return pick(e);
            }
        }
        let e = self.objective.evaluate(x);
        let out = pick(&e);
        *last = Some((x.to_vec(), e));
        out
    }
}

impl<O: Smooth> CostFunction for Cached<'_, O> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(x, Evaluation::cost))
    }
}

impl<O: Smooth> Gradient for Cached<'_, O> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(x, |e| e.gradient.clone()))
    }
}

#[cfg(test)]
mod tests;
