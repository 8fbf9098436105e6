//! The evaluation report files: `eval.json` (every report), `eval.md` (the markdown table) and,
//! for one run, `workspace_map.png`.

use super::run_dir::io;
use crate::error::{Error, Result};
use crate::task::EvalReport;
use std::path::{Path, PathBuf};

/// What [`write_report`] wrote.
#[derive(Clone, Debug)]
pub struct ReportFiles {
    /// `<out>/eval.json`.
    pub json: PathBuf,
    /// `<out>/eval.md`.
    pub markdown: PathBuf,
    /// The markdown table (as in `eval.md`).
    pub table: String,
}

/// Writes `eval.json` and `eval.md` of `reports` into `out` (created if needed).
pub fn write_report(out: &Path, reports: &[EvalReport]) -> Result<ReportFiles> {
    io(out, std::fs::create_dir_all(out))?;
    let json = out.join("eval.json");
    let text = serde_json::to_string_pretty(reports).map_err(|e| Error::InvalidArgument {
        what: "eval report".into(),
        message: e.to_string(),
    })?;
    io(&json, std::fs::write(&json, text))?;
    let markdown = out.join("eval.md");
    let table = EvalReport::markdown_table(reports);
    io(&markdown, std::fs::write(&markdown, &table))?;
    Ok(ReportFiles {
        json,
        markdown,
        table,
    })
}

/// One run's report: the workspace map (errors 0 → 0.3 m), `eval.json` and `eval.md` in `out`.
pub fn write_single_report(out: &Path, report: EvalReport) -> Result<ReportFiles> {
    io(out, std::fs::create_dir_all(out))?;
    report.workspace_map(&out.join("workspace_map.png"), 0.3)?;
    write_report(out, &[report])
}
