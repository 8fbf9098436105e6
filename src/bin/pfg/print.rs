//! What the `pfg` commands print: tables, progress lines and where the files are.

use pfg::task::ArmAction;
use pfg::workflow::{
    AblationProgress, ExportedRun, FinalReturn, PlayRow, PlaySummary, QuickstartFiles,
    QuickstartStage, Recording, ReportFiles,
};
use std::path::Path;

/// A written report's table and files.
pub fn report(files: &ReportFiles) {
    print!("{}", files.table);
    println!(
        "wrote {} and {}",
        files.json.display(),
        files.markdown.display()
    );
}

/// `pfg train`'s closing lines: the final returns and where the files are.
pub fn trained(dir: &Path, finals: &[FinalReturn]) {
    for f in finals {
        println!(
            "final mean episode return ({}) {:.2} after {:.0} environment steps",
            f.stream, f.value, f.env_steps
        );
    }
    println!(
        "log {}, checkpoint {}, curve {}",
        dir.join("log.csv").display(),
        dir.join("checkpoint.json").display(),
        dir.join("learning_curve.png").display()
    );
}

/// A data-parallel rank's communication: what it handed to the collectives, per iteration.
pub fn communication(rank: usize, size: usize, bytes: u64, iterations: usize) {
    eprintln!(
        "rank {rank} of {size}: {:.1} MB through the collectives ({:.1} kB per iteration)",
        bytes as f64 / 1e6,
        bytes as f64 / 1e3 / iterations.max(1) as f64
    );
}

/// `pfg play`'s table header.
pub fn play_header(run: &Path) {
    println!(
        "policy of {}; env 0 every 0.5 s, errors averaged over all envs",
        run.display()
    );
    println!(
        "   t [s]   cmd vx   vy    wz  |  v_x   v_y   w_z  |  mean LVTE  AVTE  EE pos err  FS  falls"
    );
}

/// One row of `pfg play`'s table.
pub fn play_row(row: &PlayRow) {
    println!(
        "{:8.2}  {:6.2} {:5.2} {:5.2} | {:5.2} {:5.2} {:5.2} |  {:9.3} {:5.3} {:10.3} {:3} {:5}",
        row.time,
        row.command.vx,
        row.command.vy,
        row.command.wz,
        row.velocity[0],
        row.velocity[1],
        row.velocity[2],
        row.linear_error,
        row.angular_error,
        row.ee_error,
        row.feasible,
        row.falls
    );
}

/// `pfg play`'s closing lines: the run's training budget, the falls, what was recorded.
pub fn played(summary: &PlaySummary, recording: &Recording) {
    let seconds = summary.steps as f64 * summary.control_dt;
    println!(
        "({} iterations, {} env steps of training; {} falls in {seconds:.1} s)",
        summary.iteration, summary.env_steps, summary.falls
    );
    recorded(
        summary,
        recording.gif.as_deref(),
        recording.frames.as_deref(),
    );
}

/// The recorded GIF and PNG frames of a play.
pub fn recorded(summary: &PlaySummary, gif: Option<&Path>, frames: Option<&Path>) {
    if let Some(path) = gif {
        println!(
            "wrote {} ({} frames, {:.1} s of env 0 at {} × {}, {:.1} fps: a frame every {} control steps)",
            path.display(),
            summary.gif_frames,
            summary.steps as f64 * summary.control_dt,
            summary.frame_size.0,
            summary.frame_size.1,
            1.0 / (summary.frame_every as f64 * summary.control_dt),
            summary.frame_every
        );
    }
    if let Some(dir) = frames {
        println!(
            "wrote {} PNG frames to {}",
            summary.png_frames,
            dir.display()
        );
    }
}

/// An ablation's progress line.
pub fn ablation_progress(p: AblationProgress) {
    match p {
        AblationProgress::Training { run, from } => {
            let resumed = if from > 0 {
                format!(" (resumed at {from})")
            } else {
                String::new()
            };
            println!(
                "== {} seed {}: {} iterations × {} envs{resumed}",
                run.method, run.seed, run.iterations, run.num_envs
            )
        }
        AblationProgress::Trained(run) => println!(
            "== {} seed {}: trained already ({})",
            run.method,
            run.seed,
            run.dir.display()
        ),
        AblationProgress::Evaluated {
            run, reused: true, ..
        } => {
            eprintln!(
                "{} seed {}: evaluation on file reused",
                run.method, run.seed
            )
        }
        AblationProgress::Evaluated { run, seconds, .. } => {
            eprintln!(
                "evaluated {} seed {} in {seconds:.0} s",
                run.method, run.seed
            )
        }
    }
}

/// What `pfg export` wrote.
pub fn exported(onnx: &Path, e: &ExportedRun) {
    println!("wrote {}: {}", onnx.display(), e.summary);
    if let Some((mode, path)) = &e.action_map {
        let outputs = match mode {
            ArmAction::JointOffset => "joint offsets around the nominal pose",
            ArmAction::IkResidual => {
                "leg offsets and arm residuals on the IK prior (computed beside the network)"
            }
        };
        println!(
            "action map ({mode:?}: the outputs are {outputs}) in the file's metadata and {}",
            path.display()
        );
    }
}

/// A quickstart stage as it comes.
pub fn quickstart_stage(stage: QuickstartStage) {
    match stage {
        QuickstartStage::Training {
            config,
            share_of_committed,
        } => println!(
            "training AAC+PFG on the built-in Aliengo + Z1: {} iterations × {} envs × {} steps \
             ({share_of_committed:.1} % of the committed AAC+PFG run's samples; it learns to stand \
             and step, not yet to reach)",
            config.task.iterations, config.task.num_envs, config.ppo.steps_per_env
        ),
        QuickstartStage::Evaluating { targets, commands } => println!(
            "evaluating on {targets} targets and {commands} commands (`pfg eval` runs the paper's 5000/1000)"
        ),
        QuickstartStage::Evaluated { name, seconds } => {
            eprintln!("evaluated {name} in {seconds:.0} s")
        }
        QuickstartStage::NoDocumented(dir) => println!(
            "(no committed run at {}: run from the repository root to compare with it)",
            dir.display()
        ),
        QuickstartStage::OtherRobot(dir) => println!(
            "(the committed run at {} is of another robot: not compared; give --documented a \
             run of this config's robot)",
            dir.display()
        ),
    }
}

/// The quickstart's table, GIFs and the next commands to run.
pub fn quickstart_done(files: &QuickstartFiles) {
    report(&files.report);
    recorded(&files.play, Some(&files.gif), None);
    println!();
    println!("watch:   {}  (this run)", files.gif.display());
    if let Some(gif) = &files.documented_gif {
        println!("         {}  (the committed AAC+PFG policy)", gif.display());
    }
    println!(
        "next:    cargo run --release -- train --config configs/aac_pfg.toml --set task.iterations=2000 --set runner.dir=runs/final"
    );
    println!(
        "         (the paper's method at the committed run's budget: 2000 iterations × 128 envs, \
         48 min here), then `cargo run --release -- eval --run runs/final`"
    );
    println!(
        "         cargo run --release -- train --config configs/unified_symmetric.toml  (the documented \
         run: AAC+PFG with the library's extensions and mirror symmetry, 3400 iterations, 68 min \
         here, results/unified)"
    );
}
