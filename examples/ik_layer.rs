//! Trains a small MLP through the differentiable IK layer: the network maps a target pose to an
//! end-effector pose command, the IK layer turns it into Z1 joint angles, tensor FK gives the
//! reached pose, and the loss is the squared pose error `|target ⊖ FK(IK(net(target)))|²`.
//! Gradients flow FK → IK layer (implicit-function backward) → network.
//!
//! ```text
//! cargo run --release --example ik_layer [-- --steps 300 --out runs/ik_layer_loss.png]
//! ```
//!
//! The network starts near a constant output (small last-layer weights), so early commands miss;
//! the loss falls as it learns to command the targets. Prints the loss and writes its curve.

mod common;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Module, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use pfg::diffsim::{IkLayer, TensorChain, lie, poses_to_tensor};
use pfg::kinematics::{FkTargets, robots};
use pfg::math::Real;

struct Net {
    l1: candle_nn::Linear,
    l2: candle_nn::Linear,
    l3: candle_nn::Linear,
}

impl Net {
    fn new(vb: VarBuilder) -> candle_core::Result<Self> {
        let l3 = candle_nn::linear(64, 9, vb.pp("out"))?;
        Ok(Net {
            l1: candle_nn::linear(9, 64, vb.pp("l1"))?,
            l2: candle_nn::linear(64, 64, vb.pp("l2"))?,
            l3,
        })
    }
    /// Target features (6-D rotation, position) → command (6-D rotation, position), as a
    /// residual around a fixed reference pose command.
    fn forward(&self, x: &Tensor, reference: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.l1.forward(x)?.elu(1.0)?;
        let h = self.l2.forward(&h)?.elu(1.0)?;
        (self.l3.forward(&h)? * 0.1)?.broadcast_add(reference)
    }
}

fn features(poses: &[pfg::math::Pose], dev: &Device) -> candle_core::Result<Tensor> {
    let v: Vec<f64> = poses
        .iter()
        .flat_map(|t| {
            let r = t.rotation.matrix();
            let p = t.translation.vector;
            [
                r[(0, 0)],
                r[(1, 0)],
                r[(2, 0)],
                r[(0, 1)],
                r[(1, 1)],
                r[(2, 1)],
                p.x,
                p.y,
                p.z,
            ]
        })
        .collect();
    Tensor::from_vec(v, (poses.len(), 9), dev)
}

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// Training steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Targets per batch.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// The loss figure.
    #[arg(long, default_value = "runs/ik_layer_loss.png")]
    out: String,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let steps: usize = args.steps;
    let batch: usize = args.batch;
    let out: String = args.out.clone();
    let dev = Device::Cpu;
    let arm = robots::z1_chain();
    let layer = IkLayer::new(arm.clone(), 40);
    let fk = TensorChain::new(&arm, &dev, DType::F64)?;
    let varmap = VarMap::new();
    let net = Net::new(VarBuilder::from_varmap(&varmap, DType::F64, &dev))?;
    // candle's CPU generator cannot be seeded: redraw the weights from a seeded generator.
    pfg::rl::deterministic_init(&varmap, 7)?;
    let mut opt = AdamW::new(
        varmap.all_vars(),
        ParamsAdamW {
            lr: 1e-3,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let home_pose = arm.forward(&robots::Z1_HOME)?;
    let reference = features(&[home_pose], &dev)?;
    let mut losses = Vec::with_capacity(steps);
    for step in 0..steps {
        let problems = FkTargets::sample(&arm, batch, 0.0, 1000 + step as u64);
        let x = features(&problems.targets, &dev)?;
        let cmd = net.forward(&x, &reference)?;
        let cmd_pose = lie::pose_from_parts(
            &lie::rotation_from_6d(&cmd.narrow(1, 0, 6)?)?,
            &cmd.narrow(1, 6, 3)?,
        )?;
        let warm = FkTargets::repeated(&robots::Z1_HOME, batch);
        let q = layer.forward(&cmd_pose, &warm)?;
        let reached = fk.forward(&q)?;
        let target_t = poses_to_tensor(&problems.targets, &dev, DType::F64)?;
        let loss = lie::ominus(&target_t, &reached)?
            .sqr()?
            .sum(1)?
            .mean_all()?;
        opt.backward_step(&loss)?;
        let l: Real = loss.to_scalar()?;
        losses.push(l);
        if step % 20 == 0 || step + 1 == steps {
            println!("step {step:>4}: mean |target ⊖ reached|² = {l:.5}");
        }
    }
    let first: Real = losses.iter().take(10).sum::<Real>() / 10.0;
    let last: Real = losses.iter().rev().take(10).sum::<Real>() / 10.0;
    println!("loss fell from {first:.5} (first 10 steps) to {last:.5} (last 10 steps)");

    let curve: Vec<(f64, f64)> = losses
        .iter()
        .enumerate()
        .map(|(i, l)| (i as f64, *l))
        .collect();
    common::ensure_parent(std::path::Path::new(&out))?;
    pfg::plot::line_plot(
        std::path::Path::new(&out),
        "Training through the IK layer",
        "step",
        "mean squared pose error",
        &[("loss", curve)],
        None,
    )?;
    println!("wrote {out}");
    Ok(())
}

fn main() {
    common::main_with(run);
}
