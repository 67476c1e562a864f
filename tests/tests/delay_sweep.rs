//! The delay sweep in-process: every controller at each delay on the same
//! seeds. A controller that ignores the operator gives the same figures at
//! every delay, `naive` degrades with the delay, and `predictor` obeys a
//! fresh command as `naive` does but is not misled by a late one.

use ward::eval::EvalConfig;
use ward_proto::ControllerKind;
use ward_sim::DelayProfile;

#[test]
fn the_sweep_runs_every_controller_at_every_delay_and_plots_them() {
    let world = ward_sim::scenario::Scenario::load(ward_sim::scenario::DEFAULT_SCENARIO)
        .expect("shipped scenario");
    let dir = std::env::temp_dir().join(format!("ward-sweep-test-{}", std::process::id()));
    let cfg = EvalConfig {
        world,
        trials: 2,
        first_seed: 1,
        delay: DelayProfile::constant(30.0),
        controllers: vec![
            ControllerKind::Naive,
            ControllerKind::Spid,
            ControllerKind::Predictor,
        ],
        duration_s: 600.0,
        threads: 2,
        progress: false,
        spid: ward_robot_agent::tuned_spid_gains(),
        trace_dir: None,
        train: None,
        train_seeds: Vec::new(),
        replay_study: false,
        noise_study: Vec::new(),
        plots_dir: Some(dir.clone()),
        policy: None,
        operator: Default::default(),
        separation: false,
        robots: None,
    };
    let r = ward::sweep::sweep(&cfg, &[0.0, 10.0]).expect("sweep runs");
    assert_eq!(
        r.sweep.iter().map(|p| p.delay_s).collect::<Vec<_>>(),
        [0.0, 10.0]
    );
    let at = |i: usize, c: &str| &r.sweep[i].controllers[c];
    for i in 0..2 {
        for c in ["naive", "spid", "predictor"] {
            assert_eq!(at(i, c).collisions, 0, "{c} at {} s", r.sweep[i].delay_s);
        }
    }
    eprintln!("{}", ward::sweep::table(&r));
    assert_eq!(
        (at(0, "spid").n_error, at(0, "spid").mean_abs_diff),
        (at(1, "spid").n_error, at(1, "spid").mean_abs_diff),
        "spid reads no command: the same at every delay"
    );
    assert!(
        at(1, "naive").n_error > 5.0 * at(0, "naive").n_error.max(1.0),
        "naive at 10 s ({}) is far worse than at 0 s ({})",
        at(1, "naive").n_error,
        at(0, "naive").n_error
    );
    // A fresh command is obeyed: far closer to naive than to spid at 0 s.
    assert!(
        at(0, "predictor").mean_abs_diff < 0.5 * at(0, "spid").mean_abs_diff,
        "predictor at 0 s: {} cm/s, spid {}",
        at(0, "predictor").mean_abs_diff,
        at(0, "spid").mean_abs_diff
    );
    // A late one is not followed: far closer than naive at 10 s, and no
    // more errors than the plan alone gives.
    assert!(
        at(1, "predictor").mean_abs_diff < 0.5 * at(1, "naive").mean_abs_diff,
        "predictor at 10 s: {} cm/s, naive {}",
        at(1, "predictor").mean_abs_diff,
        at(1, "naive").mean_abs_diff
    );
    assert!(
        at(1, "predictor").n_error <= 1.1 * at(1, "spid").n_error,
        "predictor at 10 s: {} errors, spid {}",
        at(1, "predictor").n_error,
        at(1, "spid").n_error
    );
    assert_eq!(r.plots.len(), 4, "two figures, SVG and PNG: {:?}", r.plots);
    assert!(r.plots.iter().all(|p| std::path::Path::new(p).exists()));
    let json = serde_json::to_value(&r).expect("serialises");
    assert!(json["sweep"][1]["controllers"]["predictor"]["n_error"].is_number());
    let _ = std::fs::remove_dir_all(&dir);
}
