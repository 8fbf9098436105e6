//! GEMM rate of faer's matmul and candle's CPU matmul at the MLP's shapes (f32, row-major,
//! `C (m, n) = A (m, k) · B (k, n)`), medians of 15 runs, GFLOP/s = 2mnk / time:
//! `cargo run --release --example gemm_rate`. Columns: faer on its own rayon split, faer on one
//! thread, `pfg::rl::fused::split_product` (sequential faer blocks side by side, one per
//! thread: what the fused layers run), candle.
//!
//! Then the GEMM floor of `benches/ppo.rs`'s `ppo_train_step_4096`: every product one train
//! step runs (minibatch 4096; actor 77→[512,256,128]→18 and critic 256→[512,256,128]→1; per layer
//! the forward `x Wᵀ`, the weight gradient `dᵀ x` and, past the first layer, the input gradient
//! `d W`, in the fused layers' orientations), each timed on its own, summed: on faer's
//! micro-kernels on one thread (÷ 2 for two ideal cores) and as `split_product` on the pool.
//! A train step cannot run faster than these products on this CPU.
use candle_core::{Device, Tensor};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use pfg::rl::fused::split_product;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() -> candle_core::Result<()> {
    let shapes = [
        (4096, 512, 77),
        (4096, 256, 512),
        (4096, 128, 256),
        (512, 256, 4096),
        (4096, 512, 256),
        // configs/aac_pfg.toml's update: minibatches of 768, layers [256, 128, 64], critic 230
        // inputs (forward x·Wᵀ, and the weight gradient dᵀ·x, which sums over the 768 rows).
        (768, 256, 230),
        (768, 128, 256),
        (768, 64, 128),
        (256, 230, 768),
        (128, 256, 768),
        (768, 256, 77),
        (256, 77, 768),
    ];
    println!("threads {}", rayon::current_num_threads());
    println!(
        "{:>18} {:>10} {:>10} {:>10} {:>10}",
        "m×n×k", "faer", "faer seq", "split", "candle"
    );
    for (m, n, k) in shapes {
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104729) % 1000) as f32 * 1e-3)
            .collect();
        let mut c = vec![0f32; m * n];
        let flops = 2.0 * (m * n * k) as f64;
        // `None`: split_product with one block per thread.
        let mut rate = |par: Option<Par>| {
            let t: Vec<f64> = (0..15)
                .map(|_| {
                    let s = Instant::now();
                    let (out, lhs, rhs) = (
                        MatMut::from_row_major_slice_mut(&mut c, m, n),
                        MatRef::from_row_major_slice(&a, m, k),
                        MatRef::from_row_major_slice(&b, k, n),
                    );
                    match par {
                        Some(par) => matmul(out, Accum::Replace, lhs, rhs, 1.0f32, par),
                        None => split_product(
                            out,
                            Accum::Replace,
                            lhs,
                            rhs,
                            rayon::current_num_threads(),
                        ),
                    }
                    s.elapsed().as_secs_f64()
                })
                .collect();
            flops / median(t) / 1e9
        };
        let (f, fs, sp) = (rate(Some(Par::rayon(0))), rate(Some(Par::Seq)), rate(None));
        let ta = Tensor::from_vec(a.clone(), (m, k), &Device::Cpu)?;
        let tb = Tensor::from_vec(b.clone(), (k, n), &Device::Cpu)?;
        let mut t = Vec::new();
        for _ in 0..15 {
            let s = Instant::now();
            let _c = ta.matmul(&tb)?;
            t.push(s.elapsed().as_secs_f64());
        }
        let cr = flops / median(t) / 1e9;
        println!(
            "{:>18} {f:>10.1} {fs:>10.1} {sp:>10.1} {cr:>10.1}",
            format!("{m}×{n}×{k}")
        );
    }
    train_step_floor();
    Ok(())
}

/// One product of a train step: `out (m × n) = lhs (m × k) · rhs (k × n)` with the operands as
/// the fused layers view them.
#[derive(Clone, Copy)]
enum Orientation {
    /// Forward `x (B, k) · W (n, k)ᵀ`.
    Forward,
    /// Input gradient `d (B, n) · W (n, k)`.
    InputGrad,
    /// Weight gradient `d (B, n)ᵀ · x (B, k)`.
    WeightGrad,
}

/// Median seconds of `runs` products of `(batch, fan_in, fan_out)` in `o`, on `blocks` blocks.
fn product_seconds(
    batch: usize,
    fan_in: usize,
    fan_out: usize,
    o: Orientation,
    blocks: usize,
) -> f64 {
    let fill =
        |n: usize| -> Vec<f32> { (0..n).map(|i| ((i * 7919) % 1000) as f32 * 1e-3).collect() };
    let (x, w, d) = (
        fill(batch * fan_in),
        fill(fan_out * fan_in),
        fill(batch * fan_out),
    );
    let (m, n) = match o {
        Orientation::Forward => (batch, fan_out),
        Orientation::InputGrad => (batch, fan_in),
        Orientation::WeightGrad => (fan_out, fan_in),
    };
    let mut out = vec![0f32; m * n];
    let t: Vec<f64> = (0..15)
        .map(|_| {
            let s = Instant::now();
            let dst = MatMut::from_row_major_slice_mut(&mut out, m, n);
            let (lhs, rhs) = match o {
                Orientation::Forward => (
                    MatRef::from_row_major_slice(&x, batch, fan_in),
                    MatRef::from_row_major_slice(&w, fan_out, fan_in).transpose(),
                ),
                Orientation::InputGrad => (
                    MatRef::from_row_major_slice(&d, batch, fan_out),
                    MatRef::from_row_major_slice(&w, fan_out, fan_in),
                ),
                Orientation::WeightGrad => (
                    MatRef::from_row_major_slice(&d, batch, fan_out).transpose(),
                    MatRef::from_row_major_slice(&x, batch, fan_in),
                ),
            };
            split_product(dst, Accum::Replace, lhs, rhs, blocks);
            s.elapsed().as_secs_f64()
        })
        .collect();
    median(t)
}

fn train_step_floor() {
    let batch = 4096;
    let nets: [(&str, &[usize]); 2] = [
        ("actor", &[77, 512, 256, 128, 18]),
        ("critic", &[256, 512, 256, 128, 1]),
    ];
    let threads = rayon::current_num_threads();
    let (mut seq, mut split, mut flops) = (0.0, 0.0, 0.0);
    for (_, widths) in nets {
        for (layer, pair) in widths.windows(2).enumerate() {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let mut kinds = vec![Orientation::Forward, Orientation::WeightGrad];
            if layer > 0 {
                kinds.push(Orientation::InputGrad);
            }
            for o in kinds {
                seq += product_seconds(batch, fan_in, fan_out, o, 1);
                split += product_seconds(batch, fan_in, fan_out, o, threads);
                flops += 2.0 * (batch * fan_in * fan_out) as f64;
            }
        }
    }
    println!(
        "\nppo_train_step_4096's products: {:.2} GFLOP; one thread {:.1} ms (÷ 2: {:.1} ms), \
         split_product on {threads} threads {:.1} ms ({:.0} GFLOP/s)",
        flops / 1e9,
        seq * 1e3,
        seq * 1e3 / 2.0,
        split * 1e3,
        flops / split / 1e9
    );
}
