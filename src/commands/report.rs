//! `inclino report`: the static HTML report of a period of a results archive; the work is
//! in the library (`inclino::report`, docs/results-archive.md, "Reports").

pub use crate::report::ReportOptions;

pub fn report(o: &ReportOptions) -> Result<String, String> {
    crate::report::report(o).map_err(|e| e.to_string())
}
