//! Structural monitoring around the `movement` stage: the baseline file (`baseline`), the
//! site's `[[alarms]]` tables and channel keys resolved into the stages' `Monitoring`
//! (`alarms`), and the robust statistics both the baseline and its tests use (`robust`).
//! docs/monitoring.md is the manual.

pub mod alarms;
pub mod baseline;
pub mod robust;
