//! External magnetic anomaly ("type 2"): checks of |g|, |T| and dip against the site
//! reference.

pub mod stage;

pub use stage::{AnomalyConfig, AnomalyStage};
