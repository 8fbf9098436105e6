//! The paper's Fig. 3 scene: a target near the ground in front of the Aliengo + Z1. argmin's
//! L-BFGS on `−log F_soft` over trunk height, roll and pitch ([`feasible_trunk_pose`]) moves the
//! trunk to a pose where the binary `FS` becomes 1.
//!
//! ```text
//! cargo run --release --example soft_feasibility [-- --out runs/soft_feasibility.png]
//! ```
//!
//! Prints the solver's path (recorded by an argmin observer: height, pitch, F_soft, FS) and
//! writes a PNG of F_soft over (height, pitch) with the FS = 1 region outlined and the path on it.

mod common;

use argmin::core::observers::Observe;
use argmin::core::{KV, State};
use pfg::diffsim::{
    SoftFeasibility, TrunkSearchOptions, TrunkSearchState, feasible_trunk_pose_observed,
};
use pfg::kinematics::ArmFeasibility;
use pfg::math::{Pose, Real, Rot3};
use plotters::prelude::*;

const H_RANGE: (Real, Real) = (0.20, 0.50);
const P_RANGE: (Real, Real) = (-0.2, 0.8);

/// The target: 0.75 m ahead of the trunk origin, 5 cm above the ground, flange pointing down.
fn target() -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(0.75, 0.0, 0.05),
        Rot3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
    )
}

fn trunk(h: Real, p: Real) -> Pose {
    pfg::math::pose_from_xyz_rpy([0.0, 0.0, h], [0.0, p, 0.0])
}

fn fs_of(fs: &ArmFeasibility, h: Real, p: Real, warm: &[Real]) -> pfg::Result<bool> {
    Ok(fs.check(&trunk(h, p), &target(), warm, warm)?.feasible)
}

/// An argmin observer that prints every iterate of the search as it happens.
struct PathPrinter {
    options: TrunkSearchOptions,
    fs: ArmFeasibility,
    warm: Vec<Real>,
    /// Iterates printed so far.
    count: usize,
}

impl PathPrinter {
    fn print(&mut self, state: &TrunkSearchState) -> Result<(), argmin::core::Error> {
        if let Some(u) = state.get_param() {
            let [h, roll, p] = self.options.decode(u);
            let t = pfg::math::pose_from_xyz_rpy([0.0, 0.0, h], [roll, p, 0.0]);
            let feasible = self
                .fs
                .check(&t, &target(), &self.warm, &self.warm)
                .map(|f| f.feasible)
                .unwrap_or(false);
            println!(
                "{:>4} {h:>8.4} {roll:>8.4} {p:>8.4} {:>10.4e} {:>3}",
                self.count,
                (-state.get_cost()).exp(),
                feasible as u8
            );
            self.count += 1;
        }
        Ok(())
    }
}

impl Observe<TrunkSearchState> for PathPrinter {
    fn observe_init(
        &mut self,
        _name: &str,
        state: &TrunkSearchState,
        _kv: &KV,
    ) -> Result<(), argmin::core::Error> {
        self.print(state)
    }

    fn observe_iter(
        &mut self,
        state: &TrunkSearchState,
        _kv: &KV,
    ) -> Result<(), argmin::core::Error> {
        self.print(state)
    }
}

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// The figure.
    #[arg(long, default_value = "runs/soft_feasibility.png")]
    out: String,
}

fn run() -> pfg::Result<()> {
    let out = <Args as clap::Parser>::parse().out;
    let sf = SoftFeasibility::aliengo_z1();
    let fs = ArmFeasibility::aliengo_z1();
    // A reaching-forward-and-down arm configuration as the common warm start.
    let seed = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];

    // L-BFGS on −log F_soft from the nominal stance, within the plotted box.
    let options = TrunkSearchOptions {
        height: [H_RANGE.0, H_RANGE.1],
        pitch: [P_RANGE.0, P_RANGE.1],
        ..Default::default()
    };
    println!(
        "{:>4} {:>8} {:>8} {:>8} {:>10} {:>3}",
        "iter", "h [m]", "roll", "pitch", "F_soft", "FS"
    );
    let printer = PathPrinter {
        options: options.clone(),
        fs: ArmFeasibility::aliengo_z1(),
        warm: seed.to_vec(),
        count: 0,
    };
    let search =
        feasible_trunk_pose_observed(&sf, &trunk(0.42, 0.0), &target(), &seed, &options, printer)?;
    let b = search.best;
    let feasible = fs_of(&fs, b.height, b.pitch, &search.q_arm)?;
    println!(
        "L-BFGS stopped after {} iterations ({}): height {:.3} m, pitch {:.3} rad, F_soft {:.3}, FS = {}",
        search.iterations,
        search.termination,
        b.height,
        b.pitch,
        b.f_soft(),
        feasible as u8,
    );
    let path: Vec<(Real, Real)> = search.path.iter().map(|p| (p.height, p.pitch)).collect();

    // The F_soft map over the grid, batched.
    let (nh, np) = (48, 48);
    let grid: Vec<(Real, Real)> = (0..nh)
        .flat_map(|i| {
            (0..np).map(move |j| {
                (
                    H_RANGE.0 + (H_RANGE.1 - H_RANGE.0) * (i as Real + 0.5) / nh as Real,
                    P_RANGE.0 + (P_RANGE.1 - P_RANGE.0) * (j as Real + 0.5) / np as Real,
                )
            })
        })
        .collect();
    let mut gwarm: Vec<Real> = grid.iter().flat_map(|_| seed).collect();
    let trunks: Vec<Pose> = grid.iter().map(|(h, p)| trunk(*h, *p)).collect();
    let fmap: Vec<Real> = sf
        .evaluate_with_lean(&trunks, &vec![target(); grid.len()], &mut gwarm)?
        .iter()
        .map(|s| s.value)
        .collect();
    let fsmap: Vec<bool> = grid
        .iter()
        .enumerate()
        .map(|(k, (h, p))| fs_of(&fs, *h, *p, &gwarm[k * 6..k * 6 + 6]))
        .collect::<pfg::Result<_>>()?;
    println!(
        "grid: F_soft in [{:.3e}, {:.3}], FS = 1 on {} of {} cells",
        fmap.iter().cloned().fold(1.0, Real::min),
        fmap.iter().cloned().fold(0.0, Real::max),
        fsmap.iter().filter(|x| **x).count(),
        grid.len()
    );

    let text = pfg::plot::has_font();
    common::ensure_parent(std::path::Path::new(&out))?;
    let root = BitMapBackend::new(&out, (760, 640)).into_drawing_area();
    let plot_err = |e: String| pfg::Error::InvalidArgument {
        what: "plot".into(),
        message: e,
    };
    root.fill(&WHITE).map_err(|e| plot_err(e.to_string()))?;
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(20)
        .x_label_area_size(if text { 50 } else { 10 })
        .y_label_area_size(if text { 60 } else { 10 });
    if text {
        builder.caption(
            "F_soft over trunk pose; FS = 1 outlined; L-BFGS path",
            ("sans-serif", 20),
        );
    }
    let mut chart = builder
        .build_cartesian_2d(P_RANGE.0..P_RANGE.1, H_RANGE.0..H_RANGE.1)
        .map_err(|e| plot_err(e.to_string()))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("trunk pitch [rad] (nose down > 0)")
            .y_desc("trunk height [m]");
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(|e| plot_err(e.to_string()))?;
    let (dh, dp) = (
        (H_RANGE.1 - H_RANGE.0) / nh as Real,
        (P_RANGE.1 - P_RANGE.0) / np as Real,
    );
    chart
        .draw_series(
            grid.iter()
                .zip(&fmap)
                .zip(&fsmap)
                .map(|(((h, p), f), feas)| {
                    let v = f.clamp(0.0, 1.0);
                    let color = RGBColor(
                        (255.0 * v) as u8,
                        (60.0 + 120.0 * v) as u8,
                        (255.0 * (1.0 - v)) as u8,
                    );
                    let style = if *feas {
                        color.mix(1.0).filled()
                    } else {
                        color.mix(0.55).filled()
                    };
                    Rectangle::new(
                        [(p - dp / 2.0, h - dh / 2.0), (p + dp / 2.0, h + dh / 2.0)],
                        style,
                    )
                }),
        )
        .map_err(|e| plot_err(e.to_string()))?;
    chart
        .draw_series(
            grid.iter()
                .zip(&fsmap)
                .filter(|(_, f)| **f)
                .map(|((h, p), _)| {
                    Rectangle::new(
                        [(p - dp / 2.0, h - dh / 2.0), (p + dp / 2.0, h + dh / 2.0)],
                        BLACK.stroke_width(1),
                    )
                }),
        )
        .map_err(|e| plot_err(e.to_string()))?;
    chart
        .draw_series(LineSeries::new(
            path.iter().map(|(h, p)| (*p, *h)),
            WHITE.stroke_width(3),
        ))
        .map_err(|e| plot_err(e.to_string()))?;
    chart
        .draw_series(
            path.iter()
                .map(|(h, p)| Circle::new((*p, *h), 3, WHITE.filled())),
        )
        .map_err(|e| plot_err(e.to_string()))?;
    root.present().map_err(|e| plot_err(e.to_string()))?;
    println!("wrote {out}");
    Ok(())
}

fn main() {
    common::main_with(run);
}
