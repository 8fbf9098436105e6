//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The vendor robot folder `../shared/robots` beside the checkout (or `$PFG_SHARED_ROBOTS`),
/// when present. Prints why a test is skipped when it is not — unless `$PFG_REQUIRE_VENDOR` is
/// set (CI sets it: there the files must be present), when a missing file fails the test.
pub fn vendor_file(rel: &str, test: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("PFG_SHARED_ROBOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/robots"));
    let p = dir.join(rel);
    if p.is_file() {
        Some(p)
    } else if std::env::var_os("PFG_REQUIRE_VENDOR").is_some() {
        panic!(
            "{test}: vendor file {} not found and PFG_REQUIRE_VENDOR is set",
            p.display()
        );
    } else {
        eprintln!(
            "SKIPPED {test}: vendor file {} not found (set PFG_SHARED_ROBOTS or place ../shared/robots beside the checkout)",
            p.display()
        );
        None
    }
}

/// The task without domain randomization, perturbations, reset noise or observation noise.
pub fn quiet_task_cfg() -> pfg::task::LocoManipConfig {
    let mut cfg = pfg::task::LocoManipConfig::default();
    cfg.sim.randomization = pfg::sim::RandomizationOptions::disabled();
    cfg.sim.perturbation = pfg::sim::PerturbationOptions::disabled();
    cfg.sim.reset_noise = pfg::sim::ResetNoise::none();
    cfg.noise.enabled = false;
    cfg
}

/// Maximum absolute difference between two poses' homogeneous matrices.
pub fn pose_diff(a: &pfg::math::Pose, b: &pfg::math::Pose) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).amax()
}

/// Value at the `p`-th percentile (0..=100) by nearest rank.
pub fn percentile(values: &[f64], p: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let k = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[k.saturating_sub(1).min(v.len() - 1)]
}

/// `∂(Σ y)/∂x` as a flat `f64` vector, for a tensor `y` built from the variable `x`.
pub fn grad_of(y: &candle_core::Tensor, x: &candle_core::Var) -> Vec<f64> {
    let g = y.sum_all().unwrap().backward().unwrap();
    g.get(x.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_dtype(candle_core::DType::F64)
        .unwrap()
        .to_vec1()
        .unwrap()
}
