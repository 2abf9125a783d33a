//! `inclino report`: the static HTML report of a period of a results archive; the work is
//! in the library (`inclino::report`, docs/results-archive.md, "Reports").

pub use inclino::report::ReportOptions;

pub fn report(o: &ReportOptions) -> Result<String, inclino::report::ReportError> {
    inclino::report::report(o)
}
