//! How accurate is a sensor of a given grade at a given site? The paper's analytic error
//! bounds (`analytic`) next to a Monte Carlo over the forward model (`monte_carlo`),
//! across the working range of orientations and temperatures (`spec`).
//!
//! The bounds and the simulation answer the same question for an uncompensated sensor:
//! how far the angles are off when the grade's errors are not calibrated out.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `analytic`: the paper's analytic error bounds.
//! - `monte_carlo`: Monte Carlo over the forward model.
//! - `spec`: the grade, site and working range a budget is for.
//! - `PaperBounds`, `Terms`, `paper_bounds`: re-exported from `analytic`.
//! - `Sample`, `Spread`, `simulate`, `spread`: re-exported from `monte_carlo`.
//! - `Angle`, `DipTerm`, `Draw`, `Grade`, `WorkingRange`: re-exported from `spec`.
//! - `Budget`, `budget`: the budget over a grade and working range.

#![forbid(unsafe_code)]

pub mod analytic;
pub mod monte_carlo;
pub mod spec;

pub use analytic::{PaperBounds, Terms, paper_bounds};
pub use monte_carlo::{Sample, Spread, simulate, spread};
pub use spec::{Angle, DipTerm, Draw, Grade, WorkingRange};

/// A whole budget: the paper's bounds, the simulated samples and their spread per angle
/// (`[zenith, azimuth, sighting]`).
#[derive(Debug, Clone)]
pub struct Budget {
    pub paper: PaperBounds,
    pub samples: Vec<Sample>,
    pub spread: [Spread; 3],
}

/// Computes the budget of `grade` at dip `dip_rad` over `range`.
pub fn budget(
    grade: &Grade,
    dip_rad: f64,
    range: &WorkingRange,
    dip_term: DipTerm,
    draw: Draw,
    samples: usize,
    seed: u64,
) -> Budget {
    let paper = paper_bounds(grade, dip_rad, range, dip_term);
    let samples = simulate(grade, dip_rad, range, draw, samples, seed);
    let spread = Angle::ALL.map(|a| monte_carlo::spread(&samples, a));
    Budget {
        paper,
        samples,
        spread,
    }
}
