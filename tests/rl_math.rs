//! PPO building blocks against hand-computed values: GAE with a termination and a time-out in
//! the batch, and the running normaliser against two-pass statistics.

use pfg::math::NnReal;
use pfg::rl::{GaeInputs, RunningNormalizer, gae};

#[test]
fn gae_matches_hand_computed_values_with_termination_and_timeout() {
    // (T, N) = (3, 2), row-major: index t * 2 + env. γ = 0.9, λ = 0.5.
    // env 0 terminates at t = 1 (next value 9 must be ignored); env 1 times out at t = 1
    // (bootstrapped with V(s_2) = 4 of its own last observation, not V(s_1) = 2).
    let rewards = [1.0, 0.0, 2.0, 1.0, 3.0, 0.0];
    let values = [0.5, 1.0, 1.0, 2.0, 1.5, 3.0];
    let next_values = [1.0, 2.0, 9.0, 4.0, 2.0, 1.0];
    let terminated = [false, false, true, false, false, false];
    let truncated = [false, false, false, true, false, false];
    let (a, r) = gae(
        GaeInputs {
            rewards: &rewards,
            values: &values,
            next_values: &next_values,
            terminated: &terminated,
            truncated: &truncated,
        },
        2,
        0.9,
        0.5,
    )
    .unwrap();
    // env 0: δ2 = 3 + 0.9·2 − 1.5 = 3.3; δ1 = 2 − 1 = 1 (terminal, chain cut); A0 = 1.4 + 0.45·1 = 1.85.
    // env 1: δ2 = 0.9·1 − 3 = −2.1; δ1 = 1 + 0.9·4 − 2 = 2.6 (cut); A0 = 0.8 + 0.45·2.6 = 1.97.
    let want_a = [1.85, 1.97, 1.0, 2.6, 3.3, -2.1];
    for (got, want) in a.iter().zip(want_a) {
        assert!((got - want).abs() < 1e-6, "{a:?}");
    }
    for i in 0..6 {
        assert!((r[i] - (a[i] + values[i])).abs() < 1e-6);
    }
    // The rsl_rl-style bootstrap from V(s_t) would give δ1 = 1 + 0.9·2 − 2 = 0.8 for env 1.
    // What the next values feed: the time-out's (index 3) is bootstrapped, ∂A₃/∂V' = γ = 0.9;
    // the termination's (index 2, the 9) is ignored.
    let with_next = |k: usize, v: f32| {
        let mut nv = next_values;
        nv[k] = v;
        gae(
            GaeInputs {
                rewards: &rewards,
                values: &values,
                next_values: &nv,
                terminated: &terminated,
                truncated: &truncated,
            },
            2,
            0.9,
            0.5,
        )
        .unwrap()
        .0
    };
    let a_timeout = with_next(3, 5.0); // V(s_2) of env 1: 4 → 5
    assert!((a_timeout[3] - (2.6 + 0.9)).abs() < 1e-6, "{a_timeout:?}");
    assert!(
        (a_timeout[1] - (1.97 + 0.45 * 0.9)).abs() < 1e-6,
        "{a_timeout:?}"
    );
    assert_eq!(with_next(2, -100.0), a, "the terminal next value was used");
}

#[test]
fn gae_rejects_mismatched_buffers() {
    let e = gae(
        GaeInputs {
            rewards: &[0.0; 4],
            values: &[0.0; 3],
            next_values: &[0.0; 4],
            terminated: &[false; 4],
            truncated: &[false; 4],
        },
        2,
        0.99,
        0.95,
    )
    .unwrap_err();
    assert!(e.to_string().contains("values"), "{e}");
    assert!(
        gae(
            GaeInputs {
                rewards: &[0.0; 4],
                values: &[0.0; 4],
                next_values: &[0.0; 4],
                terminated: &[false; 4],
                truncated: &[false; 4]
            },
            3,
            0.99,
            0.95
        )
        .is_err()
    );
}

#[test]
fn normalizer_matches_two_pass_statistics_in_any_batch_order() {
    let data: Vec<f32> = (0..300)
        .map(|i| ((i * 37 % 101) as f32) * 0.1 - 3.0 + if i % 3 == 1 { 100.0 } else { 0.0 })
        .collect();
    let d = 3;
    let rows = data.len() / d;
    let mut a = RunningNormalizer::new(d);
    for chunk in data.chunks(d * 7) {
        a.update(chunk).unwrap();
    }
    let mut b = RunningNormalizer::new(d);
    for chunk in data.chunks(d * 19).rev() {
        b.update(chunk).unwrap();
    }
    for j in 0..d {
        let col: Vec<f64> = (0..rows).map(|r| data[r * d + j] as f64).collect();
        let mean = col.iter().sum::<f64>() / rows as f64;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / rows as f64;
        for n in [&a, &b] {
            assert!(
                (n.mean()[j] - mean).abs() < 1e-9
                    && (n.variance()[j] - var).abs() < 1e-9 * (1.0 + var)
            );
        }
    }
    assert_eq!(a.count(), rows as f64);
    // Normalised data has zero mean and unit variance per feature.
    let mut x = data.clone();
    a.normalize(&mut x).unwrap();
    for j in 0..d {
        let col: Vec<f64> = (0..rows).map(|r| x[r * d + j] as f64).collect();
        let mean = col.iter().sum::<f64>() / rows as f64;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / rows as f64;
        assert!(
            mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4,
            "feature {j}: {mean} {var}"
        );
    }
    // Round trip through serde keeps the statistics.
    let back: RunningNormalizer =
        serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
    assert_eq!(back, a);
}

#[test]
fn normalizer_rejects_bad_batches_and_keeps_its_state() {
    let mut n = RunningNormalizer::new(2);
    n.update(&[1.0, 2.0, 3.0, 4.0]).unwrap();
    let before = n.clone();
    let e = n.update(&[1.0, f32::NAN]).unwrap_err();
    assert!(e.to_string().contains("row 0 feature 1"), "{e}");
    assert!(n.update(&[1.0, 2.0, 3.0]).is_err());
    assert_eq!(n, before);
}

mod losses {
    use candle_core::{Device, Tensor};
    use pfg::rl::loss;

    fn t(v: &[f32]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    #[test]
    fn surrogate_matches_a_hand_case() {
        // ratios e^{Δ} = [1.5, 0.5, 1.1, 0.7] with advantages [1, 1, -2, -1], ε = 0.2:
        // min(ρA, clip(ρ)A) = [1.2, 0.5, -2.2, -0.8] → loss = -(1.2 + 0.5 - 2.2 - 0.8)/4 = 0.325.
        let ratios: [f32; 4] = [1.5, 0.5, 1.1, 0.7];
        let logp = t(&ratios.map(|r| r.ln()));
        let old = t(&[0.0; 4]);
        let (l, frac) =
            loss::surrogate_loss(&logp, &old, &t(&[1.0, 1.0, -2.0, -1.0]), 0.2).unwrap();
        assert!((l.to_scalar::<f32>().unwrap() - 0.325).abs() < 1e-6);
        assert!((frac.to_scalar::<f32>().unwrap() - 0.75).abs() < 1e-6); // 1.5, 0.5 and 0.7 are clipped
    }

    #[test]
    fn weighted_entropy_is_the_sum_of_per_dim_bonuses() {
        // Uniform coefficients: c · H. Per dim: ∂/∂ log σ_j = c_j exactly.
        let std = t(&[1.0, 2.0, 0.5]);
        let h = loss::gaussian_entropy(&std)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let w = loss::weighted_gaussian_entropy(&std, &[0.3; 3])
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((w - 0.3 * h).abs() < 1e-6, "{w} vs {}", 0.3 * h);
        let log_std = candle_core::Var::new(&[0.1f32, -0.4, 0.7], &Device::Cpu).unwrap();
        let bonus =
            loss::weighted_gaussian_entropy(&log_std.as_tensor().exp().unwrap(), &[0.0, 0.01, 2.0])
                .unwrap();
        let g: Vec<f32> = bonus
            .backward()
            .unwrap()
            .get(log_std.as_tensor())
            .unwrap()
            .to_vec1()
            .unwrap();
        for (got, want) in g.iter().zip([0.0f32, 0.01, 2.0]) {
            assert!((got - want).abs() < 1e-6, "{g:?}");
        }
        // The constant: c_j (½ + ½ log 2π) per dim.
        let one = loss::weighted_gaussian_entropy(&t(&[1.0, 1.0]), &[0.0, 2.0])
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let want = 2.0 * (0.5 + 0.5 * (2.0 * std::f32::consts::PI).ln());
        assert!((one - want).abs() < 1e-5, "{one} vs {want}");
        assert!(loss::weighted_gaussian_entropy(&std, &[0.1; 2]).is_err());
    }

    #[test]
    fn clipped_value_loss_matches_a_hand_case() {
        // V = [2, 0], V_old = [1, 1], R = [3, 0], ε = 0.5: clipped V = [1.5, 0.5];
        // max((V-R)², (Vc-R)²) = [max(1, 2.25), max(0, 0.25)] → mean 1.25.
        let l = loss::clipped_value_loss(&t(&[2.0, 0.0]), &t(&[1.0, 1.0]), &t(&[3.0, 0.0]), 0.5)
            .unwrap();
        assert!((l.to_scalar::<f32>().unwrap() - 1.25).abs() < 1e-6);
    }

    #[test]
    fn gaussian_log_prob_entropy_and_kl_match_closed_forms() {
        let a = Tensor::new(&[[0.5f32, -1.0]], &Device::Cpu).unwrap();
        let mu = Tensor::new(&[[0.0f32, 0.0]], &Device::Cpu).unwrap();
        let std = t(&[1.0, 2.0]);
        let lp = loss::gaussian_log_prob(&a, &mu, &std)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        let want = -0.5 * (0.25 + 0.25) - (2f32).ln() - (2.0 * std::f32::consts::PI).ln();
        assert!((lp - want).abs() < 1e-5, "{lp} vs {want}");
        let h = loss::gaussian_entropy(&std)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((h - (1.0 + (2.0 * std::f32::consts::PI).ln() + (2f32).ln())).abs() < 1e-5);
        let kl_same = loss::gaussian_kl(&mu, &std, &mu, &std)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        assert!(kl_same.abs() < 1e-7);
        // KL(N(0,1) ‖ N(1,2)) per dim = ln 2 + (1 + 1)/8 - 1/2.
        let one = Tensor::new(&[[1.0f32]], &Device::Cpu).unwrap();
        let zero = Tensor::new(&[[0.0f32]], &Device::Cpu).unwrap();
        let kl = loss::gaussian_kl(&zero, &t(&[1.0]), &one, &t(&[2.0]))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        assert!((kl - ((2f32).ln() + 0.25 - 0.5)).abs() < 1e-6);
    }

    #[test]
    fn advantage_normalisation_gives_zero_mean_unit_std() {
        let n = loss::normalize_advantages(&t(&[1.0, 2.0, 3.0, 10.0]))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let mean: f32 = n.iter().sum::<f32>() / 4.0;
        let var: f32 = n.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5);
    }
}

mod tensorboard {
    use pfg::rl::tensorboard::{EventWriter, crc32c, read_scalars};

    #[test]
    fn crc32c_check_value() {
        // The CRC-32C check value of "123456789" (RFC 3720, appendix B.4).
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn event_file_round_trips_scalars() {
        let dir = std::env::temp_dir().join(format!("pfg-tb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(
            3,
            &[
                ("return/reward", -123.5),
                ("policy/kl", 0.01),
                ("skip", f64::NAN),
            ],
        )
        .unwrap();
        w.scalars(4, &[("return/reward", -100.25)]).unwrap();
        let back = read_scalars(w.path()).unwrap();
        assert_eq!(
            back,
            vec![
                (3, "return/reward".into(), -123.5),
                (3, "policy/kl".into(), 0.01),
                (4, "return/reward".into(), -100.25)
            ]
        );
        // Corrupting a byte is detected by the CRC.
        let mut bytes = std::fs::read(w.path()).unwrap();
        let n = bytes.len();
        bytes[n - 6] ^= 0xff;
        std::fs::write(dir.join("corrupt"), bytes).unwrap();
        assert!(read_scalars(&dir.join("corrupt")).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

mod fused {
    use candle_core::{DType, Device, Module, Tensor, Var};
    use candle_nn::{VarBuilder, VarMap};
    use pfg::rl::Mlp;

    /// The ELU's polynomial `eˣ` against `f64` `exp` on `[−87, 0]`, and the vectorised,
    /// CPU-dispatched `elu_in_place` bit for bit against the scalar formula on that `eˣ` (every
    /// dispatch path does the same operations), positives passed through.
    #[test]
    fn elu_exp_is_accurate_and_the_same_on_every_path() {
        use pfg::rl::fused::{elu_in_place, exp_nonpositive};
        let mut worst = 0f64;
        for i in 0..=870_000 {
            let x = -(i as f32) * 1e-4;
            let got = exp_nonpositive(x) as f64;
            let want = (x as f64).exp();
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 3e-7, "worst relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-200.0), exp_nonpositive(-87.0));
        let xs: Vec<f32> = (0..1003).map(|i| (i as f32 - 700.0) * 0.031).collect();
        let mut ys = xs.clone();
        elu_in_place(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let want = if *x > 0.0 {
                *x
            } else {
                exp_nonpositive(*x) - 1.0
            };
            assert_eq!(y.to_bits(), want.to_bits(), "x = {x}");
            assert!(
                (*y as f64
                    - if *x > 0.0 {
                        *x as f64
                    } else {
                        (*x as f64).exp_m1()
                    })
                .abs()
                    < 1e-6
            );
        }
    }

    /// `split_product` (sequential faer blocks side by side) gives bit for bit the one
    /// sequential product for every block count, both accumulation modes and a transposed
    /// left factor (the weight gradient `dᵀ x`); and the fused MLP's output and gradients are
    /// the same bits on pools of 1, 2 and 3 threads (what makes a seeded run independent of
    /// the split).
    #[test]
    fn split_products_are_bit_identical_to_one_product() {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, MatMut, MatRef, Par};
        use pfg::rl::fused::split_product;
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for (m, n, k) in [(768, 256, 230), (300, 7, 5), (17, 130, 33), (256, 77, 768)] {
            let a: Vec<f32> = (0..m * k).map(|_| next()).collect();
            let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
            let b: Vec<f32> = (0..k * n).map(|_| next()).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| next()).collect();
            for accum in [Accum::Replace, Accum::Add] {
                let mut want = c0.clone();
                matmul(
                    MatMut::from_row_major_slice_mut(&mut want, m, n),
                    accum,
                    MatRef::from_row_major_slice(&a, m, k),
                    MatRef::from_row_major_slice(&b, k, n),
                    1.0f32,
                    Par::Seq,
                );
                for blocks in 1..=5 {
                    for transposed in [false, true] {
                        let mut got = c0.clone();
                        let lhs = if transposed {
                            MatRef::from_row_major_slice(&at, k, m).transpose()
                        } else {
                            MatRef::from_row_major_slice(&a, m, k)
                        };
                        split_product(
                            MatMut::from_row_major_slice_mut(&mut got, m, n),
                            accum,
                            lhs,
                            MatRef::from_row_major_slice(&b, k, n),
                            blocks,
                        );
                        let same = got
                            .iter()
                            .zip(&want)
                            .all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(
                            same,
                            "{m}×{n}×{k}, {blocks} blocks, transposed {transposed}"
                        );
                    }
                }
            }
        }
        // The fused MLP end to end on pools of different sizes.
        let dev = Device::Cpu;
        let run = |threads: usize| -> Vec<Vec<u32>> {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let vm = VarMap::new();
                let mlp = Mlp::new(
                    230,
                    &[256, 128],
                    18,
                    VarBuilder::from_varmap(&vm, DType::F32, &dev),
                )
                .unwrap();
                let params = vm.data().lock().unwrap().clone();
                let mut names: Vec<&String> = params.keys().collect();
                names.sort();
                let mut seed = 7u64;
                for name in &names {
                    let t = params[*name].as_tensor();
                    let v: Vec<f32> = (0..t.elem_count())
                        .map(|_| {
                            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                            ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.2
                        })
                        .collect();
                    params[*name]
                        .set(&Tensor::from_vec(v, t.shape(), &dev).unwrap())
                        .unwrap();
                }
                let xs: Vec<f32> = (0..768 * 230)
                    .map(|i| ((i * 37) % 101) as f32 * 0.02 - 1.0)
                    .collect();
                let x = Var::from_tensor(&Tensor::from_vec(xs, (768, 230), &dev).unwrap()).unwrap();
                let y = mlp.forward(x.as_tensor()).unwrap();
                let g = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
                let bits = |t: &Tensor| -> Vec<u32> {
                    t.flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
                        .iter()
                        .map(|v| v.to_bits())
                        .collect()
                };
                let mut out = vec![bits(&y), bits(g.get(x.as_tensor()).unwrap())];
                for name in &names {
                    out.push(bits(g.get(params[*name].as_tensor()).unwrap()));
                }
                out
            })
        };
        let one = run(1);
        assert_eq!(one, run(2), "1 vs 2 threads");
        assert_eq!(one, run(3), "1 vs 3 threads");
    }

    /// The MLP (one fused faer dense op per layer on CPU f32) against the same layers written
    /// with candle's ops: values, parameter gradients and the input gradient, at a size that
    /// runs single-threaded and one above the parallel threshold.
    #[test]
    fn fused_mlp_matches_unfused_reference() {
        let dev = Device::Cpu;
        for (input, hidden, output, rows) in
            [(5, vec![7, 3], 2, 130), (77, vec![512, 256], 18, 300)]
        {
            let vm = VarMap::new();
            let mlp = Mlp::new(
                input,
                &hidden,
                output,
                VarBuilder::from_varmap(&vm, DType::F32, &dev),
            )
            .unwrap();
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 2.0, (rows, input), &dev).unwrap()).unwrap();
            let y = mlp.forward(x.as_tensor()).unwrap();
            let params = vm.data().lock().unwrap().clone();
            let p = |n: &str| params.get(n).unwrap().as_tensor().clone();
            let mut h = x.as_tensor().clone();
            for i in 0..=hidden.len() {
                h = h
                    .matmul(&p(&format!("l{i}.weight")).t().unwrap())
                    .unwrap()
                    .broadcast_add(&p(&format!("l{i}.bias")))
                    .unwrap();
                if i < hidden.len() {
                    h = h.elu(1.0).unwrap();
                }
            }
            let (a, b): (Vec<f32>, Vec<f32>) = (
                y.flatten_all().unwrap().to_vec1().unwrap(),
                h.flatten_all().unwrap().to_vec1().unwrap(),
            );
            assert_eq!(a.len(), rows * output);
            for (u, v) in a.iter().zip(&b) {
                assert!((u - v).abs() < 1e-5 * (1.0 + v.abs()), "{u} vs {v}");
            }
            let ga = (y.sqr().unwrap().sum_all().unwrap()).backward().unwrap();
            let gb = (h.sqr().unwrap().sum_all().unwrap()).backward().unwrap();
            let mut checked: Vec<(String, &Tensor)> = params
                .iter()
                .map(|(n, v)| (n.clone(), v.as_tensor()))
                .collect();
            checked.push(("x".into(), x.as_tensor()));
            for (name, t) in checked {
                let u: Vec<f32> = ga.get(t).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                let v: Vec<f32> = gb.get(t).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                let scale = v.iter().fold(0f32, |m, t| m.max(t.abs()));
                for (s, t) in u.iter().zip(&v) {
                    assert!((s - t).abs() < 1e-4 * (1.0 + scale), "{name}: {s} vs {t}");
                }
            }
        }
    }
}

#[test]
fn lr_schedule_rule_on_hand_computed_cases() {
    use pfg::rl::LrSchedule;
    let s = LrSchedule::Adaptive {
        kl_target: 0.01,
        factor: 1.5,
        min: 1e-5,
        max: 1e-2,
        late: None,
    };
    // Above 2·target: divided; below target/2 (and > 0): multiplied; in between: kept.
    assert_eq!(s.next(1e-3, 0.021, 0), 1e-3 / 1.5);
    assert_eq!(s.next(1e-3, 0.004, 0), 1e-3 * 1.5);
    assert_eq!(s.next(1e-3, 0.01, 0), 1e-3);
    assert_eq!(
        s.next(1e-3, 0.02, 0),
        1e-3,
        "2·target exactly is not above it"
    );
    assert_eq!(
        s.next(1e-3, 0.005, 0),
        1e-3,
        "target/2 exactly is not below it"
    );
    assert_eq!(
        s.next(1e-3, 0.0, 0),
        1e-3,
        "a zero KL does not raise the rate"
    );
    // Clamped to [min, max].
    assert_eq!(s.next(1.2e-5, 1.0, 0), 1e-5);
    assert_eq!(s.next(8e-3, 1e-4, 0), 1e-2);
    assert_eq!(LrSchedule::Fixed {}.next(3e-4, 10.0, 0), 3e-4);
    // A late target of 0.02 from iteration 100: a KL of 0.03 lowers the rate before it and
    // keeps it after; 0.008 keeps it before and raises it after.
    let staged = LrSchedule::Adaptive {
        kl_target: 0.01,
        factor: 1.5,
        min: 1e-5,
        max: 1e-2,
        late: Some(pfg::rl::LateKlTarget {
            from_iteration: 100,
            kl_target: 0.02,
        }),
    };
    assert_eq!(staged.next(1e-3, 0.03, 99), 1e-3 / 1.5);
    assert_eq!(staged.next(1e-3, 0.03, 100), 1e-3);
    assert_eq!(staged.next(1e-3, 0.008, 99), 1e-3);
    assert_eq!(staged.next(1e-3, 0.008, 5000), 1e-3 * 1.5);
}

#[test]
fn bad_observation_rows_are_replaced_and_listed() {
    let mean = [0.5, -1.0, 2.0];
    let mut x = vec![
        1.0,
        2.0,
        3.0, // fine
        f32::NAN,
        0.0,
        0.0, // NaN
        0.0,
        f32::INFINITY,
        0.0, // inf
        0.0,
        0.0,
        2e6, // beyond the limit
        -1e6,
        1e6,
        0.0, // at the limit: fine
    ];
    let bad = pfg::rl::replace_bad_rows(&mut x, 1e6, &mean);
    assert_eq!(bad, vec![1, 2, 3]);
    assert_eq!(&x[0..3], &[1.0, 2.0, 3.0]);
    for r in 1..4 {
        assert_eq!(&x[3 * r..3 * r + 3], &[0.5, -1.0, 2.0]);
    }
    assert_eq!(&x[12..15], &[-1e6, 1e6, 0.0]);
    let kept = pfg::rl::rows_except(&x, 3, &bad);
    assert_eq!(kept, vec![1.0, 2.0, 3.0, -1e6, 1e6, 0.0]);
}

#[test]
fn storage_gathers_rows_and_bootstraps_from_final_observations() {
    use pfg::rl::FinalObservation;
    use pfg::rl::storage::{bootstrap_values, gather_rows};
    let m: Vec<NnReal> = (0..12).map(|x| x as NnReal).collect(); // 4 rows × 3
    assert_eq!(
        gather_rows(&m, 3, &[2, 0]),
        vec![6.0, 7.0, 8.0, 0.0, 1.0, 2.0]
    );
    // T = 2 steps, N = 2 envs, k = 2 streams: values row (t·N + i)·k + s.
    let values: Vec<NnReal> = (0..8).map(|x| x as NnReal).collect();
    let last = [100.0, 101.0, 110.0, 111.0];
    let finals = [FinalObservation {
        step: 0,
        env: 1,
        critic_obs: vec![],
    }];
    let next = bootstrap_values(&values, &last, &finals, &[50.0, 51.0], 2, 2);
    // Step 0 takes step 1's values, except env 1, whose episode ended: its pre-reset value.
    assert_eq!(next, vec![4.0, 5.0, 50.0, 51.0, 100.0, 101.0, 110.0, 111.0]);
}

#[test]
fn stream_gae_is_gae_on_each_stream_apart() {
    use pfg::rl::storage::stream_gae;
    use pfg::rl::{GaeInputs, gae};
    let (n, t) = (2usize, 3usize);
    let r0: Vec<NnReal> = vec![1.0, 0.5, -1.0, 2.0, 0.0, 1.5];
    let r1: Vec<NnReal> = vec![0.2, 0.1, 0.3, -0.4, 0.8, 0.0];
    let v0: Vec<NnReal> = vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    let v1: Vec<NnReal> = vec![1.1, 1.2, 1.3, 1.4, 1.5, 1.6];
    let nv0: Vec<NnReal> = vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
    let nv1: Vec<NnReal> = vec![1.3, 1.4, 1.5, 1.6, 1.7, 1.8];
    let terminated = vec![false, true, false, false, false, false];
    let truncated = vec![false, false, false, true, false, false];
    let interleave = |a: &[NnReal], b: &[NnReal]| -> Vec<NnReal> {
        a.iter().zip(b).flat_map(|(x, y)| [*x, *y]).collect()
    };
    let (adv, ret) = stream_gae(
        &interleave(&r0, &r1),
        &interleave(&v0, &v1),
        &interleave(&nv0, &nv1),
        &terminated,
        &truncated,
        n,
        2,
        0.99,
        0.95,
    )
    .unwrap();
    assert_eq!(adv.len(), t * n * 2);
    for (s, (r, v, nv)) in [(&r0, &v0, &nv0), (&r1, &v1, &nv1)].into_iter().enumerate() {
        let (a, rt) = gae(
            GaeInputs {
                rewards: r,
                values: v,
                next_values: nv,
                terminated: &terminated,
                truncated: &truncated,
            },
            n,
            0.99,
            0.95,
        )
        .unwrap();
        for i in 0..t * n {
            assert_eq!(adv[i * 2 + s], a[i]);
            assert_eq!(ret[i * 2 + s], rt[i]);
        }
    }
}

/// The fused PPO losses (`rl::fused_loss`) against `rl::loss`'s tensor ops: every output and
/// the gradients through each differentiable output, with one group (the whole action) and with
/// advantage mixing's two; the clipped value loss with some values clipped.
mod fused_losses {
    use candle_core::{Device, Tensor, Var};
    use pfg::rl::fused_loss::{ActorLoss, ActorOut, SurrogateGroup, ValueLoss, normalize};
    use pfg::rl::loss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len(), "{what}");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
        for (i, (u, v)) in a.iter().zip(b).enumerate() {
            assert!(
                (u - v).abs() <= tol * (1.0 + scale),
                "{what}[{i}]: {u} vs {v}"
            );
        }
    }

    fn uniform(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(lo..hi)).collect()
    }

    /// `base` with each value moved by a uniform draw in `(−r, r)`.
    fn around(rng: &mut ChaCha8Rng, base: &[f32], r: f32) -> Vec<f32> {
        base.iter().map(|v| v + rng.random_range(-r..r)).collect()
    }

    #[test]
    fn fused_actor_loss_matches_the_tensor_losses() {
        let dev = Device::Cpu;
        let (b, d, clip) = (257usize, 18usize, 0.2f32);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mu_v = uniform(&mut rng, b * d, -1.0, 1.0);
        let sigma_v = uniform(&mut rng, d, 0.2, 1.2);
        let act_v = around(&mut rng, &mu_v, 1.0);
        let old_mean_v = around(&mut rng, &mu_v, 0.1);
        let old_std_v: Vec<f32> = sigma_v
            .iter()
            .map(|s| s * rng.random_range(0.9..1.1))
            .collect();
        let coefs: Vec<f64> = (0..d).map(|j| if j < 12 { 0.01 } else { 0.003 }).collect();
        let t = |v: &[f32], s: (usize, usize)| Tensor::from_slice(v, s, &dev).unwrap();
        let act = t(&act_v, (b, d));
        for groups_of in [vec![(0usize, d)], vec![(0, 12), (12, 6)]] {
            let mu = Var::from_tensor(&t(&mu_v, (b, d))).unwrap();
            let sigma = Var::from_tensor(&Tensor::new(sigma_v.as_slice(), &dev).unwrap()).unwrap();
            // The reference, per group: log-prob, ratios spread around 1 so some clip.
            let mut groups = Vec::new();
            let mut surrogate = Tensor::new(0f32, &dev).unwrap();
            let mut fractions = Vec::new();
            for &(start, len) in &groups_of {
                let lp = loss::gaussian_log_prob(
                    &act.narrow(1, start, len).unwrap(),
                    &mu.as_tensor().narrow(1, start, len).unwrap(),
                    &sigma.as_tensor().narrow(0, start, len).unwrap(),
                )
                .unwrap();
                let lp_v: Vec<f32> = lp.to_vec1().unwrap();
                let old: Vec<f32> = lp_v
                    .iter()
                    .map(|l| l + rng.random_range(-0.4..0.4))
                    .collect();
                let adv = normalize(&uniform(&mut rng, b, -2.0, 3.0));
                let (s, f) = loss::surrogate_loss(
                    &lp,
                    &Tensor::new(old.as_slice(), &dev).unwrap(),
                    &Tensor::new(adv.as_slice(), &dev).unwrap(),
                    clip as f64,
                )
                .unwrap();
                surrogate = (surrogate + s).unwrap();
                fractions.push(f.to_scalar::<f32>().unwrap());
                groups.push(SurrogateGroup {
                    start,
                    len,
                    old_log_prob: old,
                    advantages: adv,
                });
            }
            let frac = fractions.iter().sum::<f32>() / fractions.len() as f32;
            assert!(
                frac > 0.05 && frac < 0.95,
                "the case must clip some: {frac}"
            );
            let entropy = loss::gaussian_entropy(sigma.as_tensor()).unwrap();
            let bonus = loss::weighted_gaussian_entropy(sigma.as_tensor(), &coefs).unwrap();
            let kl = loss::gaussian_kl(
                &t(&old_mean_v, (b, d)),
                &Tensor::new(old_std_v.as_slice(), &dev).unwrap(),
                mu.as_tensor(),
                sigma.as_tensor(),
            )
            .unwrap()
            .mean_all()
            .unwrap();
            let out = ActorLoss {
                actions: act_v.clone(),
                groups,
                clip,
                entropy_coefs: coefs.iter().map(|c| *c as f32).collect(),
                old_mean: old_mean_v.clone(),
                old_std: old_std_v.clone(),
            }
            .apply(mu.as_tensor(), sigma.as_tensor())
            .unwrap();
            let scalar = |x: &Tensor| x.to_scalar::<f32>().unwrap();
            let want = [
                scalar(&(&surrogate - &bonus).unwrap()),
                scalar(&surrogate),
                frac,
                scalar(&entropy),
                scalar(&bonus),
                scalar(&kl),
            ];
            let got: Vec<f32> = out.to_vec1().unwrap();
            close(&format!("outputs {groups_of:?}"), &got, &want, 1e-5);
            // Gradients through every differentiable output at once, with distinct weights.
            let w = [1.0f64, 0.3, 0.0, 0.7, -0.2, 0.0];
            let objective = |parts: [&Tensor; 4]| {
                let mut acc = (parts[0] * w[0]).unwrap();
                for (p, wi) in parts[1..].iter().zip([w[1], w[3], w[4]]) {
                    acc = (acc + (*p * wi).unwrap()).unwrap();
                }
                acc
            };
            let reference_loss = (&surrogate - &bonus).unwrap();
            let g_ref = objective([&reference_loss, &surrogate, &entropy, &bonus])
                .backward()
                .unwrap();
            let g = |i| out.get(i).unwrap();
            let g_fused = objective([
                &g(ActorOut::LOSS),
                &g(ActorOut::SURROGATE),
                &g(ActorOut::ENTROPY),
                &g(ActorOut::BONUS),
            ])
            .backward()
            .unwrap();
            let flat = |g: &candle_core::backprop::GradStore, v: &Var| -> Vec<f32> {
                g.get(v.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap()
            };
            for (name, v) in [("mean", &mu), ("std", &sigma)] {
                let (a, r) = (flat(&g_fused, v), flat(&g_ref, v));
                close(&format!("d/d{name} {groups_of:?}"), &a, &r, 1e-5);
            }
        }
    }

    #[test]
    fn fused_value_loss_matches_the_tensor_loss() {
        let dev = Device::Cpu;
        let (b, k, clip) = (300usize, 2usize, 0.2f32);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let v_v = uniform(&mut rng, b * k, -3.0, 3.0);
        let old = around(&mut rng, &v_v, 0.5);
        let ret = around(&mut rng, &v_v, 2.0);
        let t = |v: &[f32]| Tensor::from_slice(v, (b, k), &dev).unwrap();
        let clipped = v_v
            .iter()
            .zip(&old)
            .filter(|(v, o)| (*v - *o).abs() > clip)
            .count();
        assert!(
            clipped > b / 4 && clipped < 3 * b / 2,
            "some clip: {clipped}"
        );
        let values = Var::from_tensor(&t(&v_v)).unwrap();
        let want =
            loss::clipped_value_loss(values.as_tensor(), &t(&old), &t(&ret), clip as f64).unwrap();
        let got = ValueLoss {
            old_values: old.clone(),
            returns: ret.clone(),
            clip,
        }
        .apply(values.as_tensor())
        .unwrap();
        close(
            "value loss",
            &[got.to_scalar::<f32>().unwrap()],
            &[want.to_scalar::<f32>().unwrap()],
            1e-5,
        );
        let grad = |loss: Tensor| -> Vec<f32> {
            let g = (loss * 1.7).unwrap().backward().unwrap();
            g.get(values.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        close("d value loss / dV", &grad(got), &grad(want), 1e-5);
    }

    #[test]
    fn fused_losses_name_disagreeing_sizes() {
        let dev = Device::Cpu;
        let mu = Tensor::zeros((4, 3), candle_core::DType::F32, &dev).unwrap();
        let sigma = Tensor::ones(3, candle_core::DType::F32, &dev).unwrap();
        let e = ActorLoss {
            actions: vec![0.0; 11],
            groups: vec![],
            clip: 0.2,
            entropy_coefs: vec![0.0; 3],
            old_mean: vec![0.0; 12],
            old_std: vec![1.0; 3],
        }
        .apply(&mu, &sigma)
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("actions 11") && e.contains("sizes disagree"),
            "{e}"
        );
        let e = ValueLoss {
            old_values: vec![0.0; 12],
            returns: vec![0.0; 11],
            clip: 0.2,
        }
        .apply(&mu)
        .unwrap_err()
        .to_string();
        assert!(e.contains("11 returns"), "{e}");
    }
}
