//! The evaluation report files: `eval.json` (every report), `eval.md` (the markdown table) and,
//! for one run, its workspace map; for `pfg eval`, the files of one evaluation named by its
//! protocol ([`EvalOutput`]), so that a look at a committed run never replaces its result.

use super::run_dir::io;
use crate::error::{Error, Result};
use crate::task::{EvalOptions, EvalReport};
use std::path::{Path, PathBuf};

/// What [`write_report`] wrote.
#[derive(Clone, Debug)]
pub struct ReportFiles {
    /// `<out>/eval.json` (or the protocol's name of it).
    pub json: PathBuf,
    /// `<out>/eval.md` (or the protocol's name of it).
    pub markdown: PathBuf,
    /// The markdown table (as in the markdown file).
    pub table: String,
}

/// Writes `eval.json` and `eval.md` of `reports` into `out` (created if needed).
pub fn write_report(out: &Path, reports: &[EvalReport]) -> Result<ReportFiles> {
    write_report_as(out, "eval", reports)
}

/// Writes `bytes` to `path` through `<path>.tmp` and a rename, so an interrupted write leaves
/// the file as it was.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    io(&tmp, std::fs::write(&tmp, bytes))?;
    io(path, std::fs::rename(&tmp, path))
}

/// Writes `<stem>.json` and `<stem>.md` of `reports` into `out` (created if needed).
fn write_report_as(out: &Path, stem: &str, reports: &[EvalReport]) -> Result<ReportFiles> {
    io(out, std::fs::create_dir_all(out))?;
    let json = out.join(format!("{stem}.json"));
    let text = serde_json::to_string_pretty(reports).map_err(|e| Error::InvalidArgument {
        what: "eval report".into(),
        message: e.to_string(),
    })?;
    write_atomically(&json, text.as_bytes())?;
    let markdown = out.join(format!("{stem}.md"));
    let table = EvalReport::markdown_table(reports);
    write_atomically(&markdown, table.as_bytes())?;
    Ok(ReportFiles {
        json,
        markdown,
        table,
    })
}

/// Where `pfg eval` writes one run's evaluation, and what it may replace. The files are named
/// by the protocol ([`EvalOptions::file_stem`]): `eval.json`, `eval.md` and
/// `workspace_map.png` for the paper's protocol, `<stem>.json`, `<stem>.md` and
/// `<stem>_workspace_map.png` for any other.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EvalOutput {
    /// The folder written into (`pfg eval`: the run folder unless `--out`).
    pub out: PathBuf,
    /// Replace a report on file that is of another protocol, checkpoint or env count (default
    /// false: refused, see [`EvalOutput::check`]).
    pub overwrite: bool,
    /// Redraw figures that exist already (default false: a figure is drawn only where missing).
    pub redraw_figures: bool,
}

impl EvalOutput {
    /// Writing into `out`, replacing nothing of another kind, drawing only missing figures.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        EvalOutput {
            out: out.into(),
            overwrite: false,
            redraw_figures: false,
        }
    }

    /// The report file of an evaluation with `options`.
    pub fn json_path(&self, options: &EvalOptions) -> PathBuf {
        self.out.join(format!("{}.json", options.file_stem()))
    }

    /// The workspace map of an evaluation with `options`.
    pub fn workspace_map_path(&self, options: &EvalOptions) -> PathBuf {
        match options.file_stem().as_str() {
            "eval" => self.out.join("workspace_map.png"),
            stem => self.out.join(format!("{stem}_workspace_map.png")),
        }
    }

    /// Refuses, before any work, an evaluation whose report file exists and holds something
    /// else: a report of other options (the protocol, the counts, the seed, the timings), of
    /// another checkpoint (`iterations` and `env_steps`; two checkpoints of different runs at
    /// the same counts are not told apart) or of another env count (`eval_envs`: the results
    /// depend on it), or a file that is not one report; unless [`EvalOutput::overwrite`]. A file
    /// of the same evaluation may be replaced (it is the same measurement, made again). Returns
    /// what the file held.
    pub fn check(&self, options: &EvalOptions, trained: Trained, eval_envs: usize) -> Result<Held> {
        let path = self.json_path(options);
        if !path.exists() {
            return Ok(Held::Nothing);
        }
        let text = io(&path, std::fs::read_to_string(&path))?;
        let held: Option<EvalReport> = serde_json::from_str::<Vec<EvalReport>>(&text)
            .ok()
            .filter(|v| v.len() == 1)
            .and_then(|mut v| v.pop());
        let (iterations, env_steps) = (trained.iterations, trained.env_steps);
        let why = match held {
            None => "it is not one run's evaluation report".to_string(),
            Some(r) if r.options != *options => format!(
                "it holds an evaluation with other options ({}) than this one ({})",
                describe(&r.options),
                describe(options)
            ),
            Some(r) if r.iterations != iterations || r.env_steps != env_steps => format!(
                "it holds the evaluation of a checkpoint at {} iterations ({} env steps), and the \
                 run's checkpoint is at {iterations} ({env_steps})",
                r.iterations, r.env_steps
            ),
            Some(r) if r.eval_envs == 0 => format!(
                "its env count is not recorded (a report written before pfg recorded it), so \
                 this evaluation on {eval_envs} envs may not be the same measurement"
            ),
            Some(r) if r.eval_envs != eval_envs => format!(
                "it was evaluated on {} envs and this evaluation runs {eval_envs} (the results \
                 depend on it)",
                r.eval_envs
            ),
            Some(_) => return Ok(Held::Same),
        };
        if self.overwrite {
            return Ok(Held::Other);
        }
        Err(Error::WouldOverwrite {
            path,
            message: format!(
                "{why}; pass --overwrite to replace it, or --out DIR to write elsewhere"
            ),
        })
    }

    /// Writes `report` (after [`EvalOutput::check`]) and its workspace map (drawn where
    /// missing or where the file held another evaluation, and always with
    /// [`EvalOutput::redraw_figures`]).
    pub fn write(&self, report: EvalReport) -> Result<ReportFiles> {
        let trained = Trained {
            iterations: report.iterations,
            env_steps: report.env_steps,
        };
        let held = self.check(&report.options, trained, report.eval_envs)?;
        io(&self.out, std::fs::create_dir_all(&self.out))?;
        let map = self.workspace_map_path(&report.options);
        if self.redraw_figures || held == Held::Other || !map.exists() {
            report.workspace_map(&map, 0.3)?;
        }
        let stem = report.options.file_stem();
        write_report_as(&self.out, &stem, &[report])
    }
}

/// What a report file held before an evaluation ([`EvalOutput::check`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Held {
    /// No file.
    Nothing,
    /// The same evaluation (options, checkpoint, env count).
    Same,
    /// Something else, replaced under [`EvalOutput::overwrite`]: its figures are redrawn.
    Other,
}

/// The training budget of the checkpoint an evaluation is of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Trained {
    /// Iterations trained.
    pub iterations: usize,
    /// Environment steps trained.
    pub env_steps: usize,
}

/// The options of a report in words, for the refusal.
fn describe(o: &EvalOptions) -> String {
    format!(
        "{} protocol, {} targets, {} commands, seed {}, command range {}, target {} s + {} s, \
         command {} s measured over {} s",
        o.protocol.name(),
        o.targets,
        o.commands,
        o.seed,
        o.command_range,
        o.target_duration_s,
        o.target_hold_s,
        o.command_s,
        o.measure_s
    )
}
