//! What the `pfg` commands do, as library functions (the CLI in `src/bin/pfg/` only parses
//! and prints): a run folder's configuration and training ([`run_dir`]), its evaluation with the
//! paper's metrics and the report files ([`report`]), watching a policy ([`play()`]), the
//! ablation ([`ablation`]), branching a run from another's checkpoint ([`branch`]), the ONNX export ([`export`]) and the quickstart ([`quickstart()`]). They return what they measured;
//! none prints (training draws the runner's progress bar when `runner.progress` is on).

pub mod ablation;
pub mod branch;
pub mod export;
pub mod play;
pub mod quickstart;
pub mod report;
pub mod run_dir;

pub use ablation::{
    AblationFiles, AblationPlan, AblationProgress, AblationRun, MethodSpec, MethodSummary,
    SeedStat, ablate,
};
pub use branch::{BRANCHABLE_FIELDS, BranchRecord, prepare_branch, train_branched};
pub use export::{ACTION_MAP_KEY, ExportedRun, action_map_from_metadata, export_run};
pub use play::{PlayOptions, PlayRow, PlaySummary, Recording, play};
pub use quickstart::{QuickstartFiles, QuickstartPlan, QuickstartStage, quickstart};
pub use report::{EvalOutput, Held, ReportFiles, Trained, write_report};
pub use run_dir::{
    EvaluatedRun, FinalReturn, check_config_matches_checkpoint, evaluate_into, evaluate_loaded,
    evaluate_run, load_for_evaluation, loco_manip_config, save_config, term_curve, train,
    train_config, train_config_on, train_configured, train_configured_on, train_on,
    write_task_curves,
};
