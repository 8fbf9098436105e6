//! The paper's Fig. 3 scene: a target near the ground in front of the Aliengo + Z1. Gradient
//! ascent on `log F_soft` over trunk height and pitch moves the trunk to a pose where the binary
//! `FS` becomes 1.
//!
//! ```text
//! cargo run --release --example soft_feasibility [-- --out soft_feasibility.png]
//! ```
//!
//! Prints the path (height, pitch, F_soft, FS) and writes a PNG of F_soft over (height, pitch)
//! with the FS = 1 region outlined and the path drawn on it.

mod common;

use candle_core::{DType, Device, Tensor, Var};
use pfg::diffsim::{SoftFeasibility, lie, poses_to_tensor};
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

/// F_soft values and their gradients w.r.t. (height, pitch).
type ValuesAndGradients = (Vec<Real>, Vec<(Real, Real)>);

/// F_soft and its gradient w.r.t. (height, pitch) for a batch of trunk states.
fn evaluate(
    sf: &SoftFeasibility,
    hp: &[(Real, Real)],
    warm: &mut [Real],
) -> pfg::Result<ValuesAndGradients> {
    let dev = Device::Cpu;
    let b = hp.len();
    let hv = Var::from_tensor(&Tensor::from_vec(
        hp.iter().map(|x| x.0).collect::<Vec<_>>(),
        (b, 1),
        &dev,
    )?)?;
    let pv = Var::from_tensor(&Tensor::from_vec(
        hp.iter().map(|x| x.1).collect::<Vec<_>>(),
        (b, 1),
        &dev,
    )?)?;
    let zeros = Tensor::zeros((b, 1), DType::F64, &dev)?;
    let xyz = Tensor::cat(&[&zeros, &zeros, hv.as_tensor()], 1)?;
    let rpy = Tensor::cat(&[&zeros, pv.as_tensor(), &zeros], 1)?;
    let trunk = lie::pose_from_xyz_rpy(&xyz, &rpy)?;
    let tgt = poses_to_tensor(&vec![target(); b], &dev, DType::F64)?;
    let f = sf.evaluate(&trunk, &tgt, warm)?;
    let grads = f.log()?.sum_all()?.backward()?;
    let gh: Vec<Real> = grads
        .get(hv.as_tensor())
        .map(|g| g.flatten_all()?.to_vec1())
        .transpose()?
        .unwrap_or(vec![0.0; b]);
    let gp: Vec<Real> = grads
        .get(pv.as_tensor())
        .map(|g| g.flatten_all()?.to_vec1())
        .transpose()?
        .unwrap_or(vec![0.0; b]);
    Ok((f.to_vec1()?, gh.into_iter().zip(gp).collect()))
}

fn fs_of(fs: &ArmFeasibility, h: Real, p: Real, warm: &[Real]) -> pfg::Result<bool> {
    let trunk = pfg::math::pose_from_xyz_rpy([0.0, 0.0, h], [0.0, p, 0.0]);
    Ok(fs.check(&trunk, &target(), warm, warm)?.feasible)
}

fn run() -> pfg::Result<()> {
    let out = std::env::args()
        .skip_while(|a| a != "--out")
        .nth(1)
        .unwrap_or_else(|| "soft_feasibility.png".into());
    let sf = SoftFeasibility::aliengo_z1();
    let fs = ArmFeasibility::aliengo_z1();
    // A reaching-forward-and-down arm configuration as the common warm start.
    let seed = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];

    // Gradient ascent on log F_soft from the nominal stance.
    let (mut h, mut p) = (0.42, 0.0);
    let mut warm = seed.to_vec();
    let mut path = vec![(h, p)];
    println!(
        "{:>4} {:>8} {:>8} {:>10} {:>3}",
        "step", "h [m]", "pitch", "F_soft", "FS"
    );
    let mut reached_at = None;
    for step in 0..200 {
        let (f, g) = evaluate(&sf, &[(h, p)], &mut warm)?;
        let feasible = fs_of(&fs, h, p, &warm)?;
        if step % 5 == 0 || feasible {
            println!(
                "{step:>4} {h:>8.4} {p:>8.4} {:>10.4e} {:>3}",
                f[0], feasible as u8
            );
        }
        if feasible {
            reached_at = Some(step);
            break;
        }
        // Normalised step of 1 cm / 0.02 rad along the gradient of log F_soft.
        let (gh, gp) = g[0];
        let norm = (gh * gh / 1e-4 + gp * gp / 4e-4).sqrt().max(1e-12);
        h = (h + 0.01 * (gh / 1e-2) / norm).clamp(H_RANGE.0, H_RANGE.1);
        p = (p + 0.02 * (gp / 2e-2) / norm).clamp(P_RANGE.0, P_RANGE.1);
        path.push((h, p));
    }
    match reached_at {
        Some(s) => {
            println!("FS became 1 after {s} gradient steps at height {h:.3} m, pitch {p:.3} rad")
        }
        None => println!(
            "FS did not become 1 within 200 steps (final height {h:.3} m, pitch {p:.3} rad)"
        ),
    }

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
    let (fmap, _) = evaluate(&sf, &grid, &mut gwarm)?;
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
            "F_soft over trunk pose; FS = 1 outlined; gradient path",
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
