mod common;
use common::{small_cfg, synth};
use ward_learner::{LearnerConfig, LearnerError, Trainer};
use ward_rl::Weighting;

#[test]
fn warmup_credit_and_cap() {
    let mut t = Trainer::new(small_cfg()).unwrap();
    assert_eq!(t.ingest(&synth(20, 1)), 20);
    assert_eq!(t.train(1000).updates, 0); // still warming up (32)
    t.ingest(&synth(80, 2));
    assert_eq!(t.pending_updates(), 100 - 32);
    let st = t.train(50);
    assert_eq!(st.updates, 50);
    assert!(st.critic_loss.is_finite() && st.mean_q.is_finite() && st.actor_loss.is_some());
    assert_eq!(t.train(1000).updates, 18);
    assert_eq!(t.train(1000), Default::default());
    assert_eq!(t.total_updates(), 68);
    // Weighted storage: Algorithm 1 copies ≥ 1 each.
    let ing = t.ingest_stats();
    assert_eq!(ing.transitions, 100);
    assert!(ing.copies > 100);
    assert_eq!(t.replay().len() as u64, ing.copies);
}

#[test]
fn updates_per_transition_fraction_and_bad_input() {
    let mut c = small_cfg();
    c.ddpg.updates_per_transition = 0.5;
    c.warmup_transitions = 0;
    c.weighting = Weighting::None;
    let mut t = Trainer::new(c).unwrap();
    t.ingest(&synth(41, 3));
    assert_eq!(t.replay().len(), 41);
    assert_eq!(t.train(u64::MAX).updates, 20); // 20.5 earned
    t.ingest(&synth(1, 4));
    assert_eq!(t.train(u64::MAX).updates, 1); // 0.5 + 0.5
    let mut bad = synth(2, 5);
    bad[0].s.push(0.0);
    bad[1].r = f32::NAN;
    assert_eq!(t.ingest(&bad), 0);
    assert_eq!(t.ingest_stats().rejected, 2);
    let mut c = small_cfg();
    c.publish_every_updates = 0;
    assert!(matches!(Trainer::new(c), Err(LearnerError::Config(_))));
    let mut c = small_cfg();
    c.ddpg.state_dim = 0;
    assert!(matches!(Trainer::new(c), Err(LearnerError::Rl(_))));
}

#[test]
fn publishes_strictly_increasing_valid_versions() {
    let mut t = Trainer::new(small_cfg()).unwrap();
    assert!(t.due_policy().is_none());
    assert_eq!(t.policy().version, 0);
    let mut versions = Vec::new();
    let mut last_params: Option<Vec<f32>> = None;
    for round in 0..6 {
        t.ingest(&synth(40, 100 + round));
        for _ in 0..4 {
            t.train(7);
            if let Some(p) = t.due_policy() {
                p.validate().unwrap();
                assert_eq!(p.layer_sizes, vec![3, 40, 40, 1]);
                assert_ne!(
                    last_params.as_ref(),
                    Some(&p.params),
                    "a new version carries new weights"
                );
                last_params = Some(p.params.clone());
                versions.push(p.version);
                assert!(t.due_policy().is_none(), "at most one per period");
            }
        }
    }
    assert!(versions.len() >= 5, "{versions:?}");
    assert_eq!(versions, (1..=versions.len() as u64).collect::<Vec<_>>());
    assert_eq!(t.policy().version, *versions.last().unwrap());
    t.policy().validate().unwrap();
    let p = t.publish_now();
    assert_eq!(p.version, versions.len() as u64 + 1);
    p.validate().unwrap();
}

#[test]
fn episode_stats_average_reward_and_q() {
    let mut t = Trainer::new(LearnerConfig {
        warmup_transitions: 0,
        ..small_cfg()
    })
    .unwrap();
    let data = synth(120, 7); // episodes 0, 1 (50 each), 2 (20)
    t.ingest(&data);
    let st = t.episode_stats();
    assert_eq!(
        st.iter().map(|e| (e.0, e.3)).collect::<Vec<_>>(),
        vec![(0, 50), (1, 50), (2, 20)]
    );
    let mean0 = data[..50].iter().map(|r| r.r as f64).sum::<f64>() / 50.0;
    assert!((st[0].1 - mean0).abs() < 1e-9);
    assert!(st.iter().all(|e| e.2.is_finite()));
    // A second robot in episode 0 pools into the same row, and has its own per-robot row.
    let mut other = synth(10, 8);
    for r in &mut other {
        r.robot = "r2".into();
    }
    t.ingest(&other);
    assert_eq!(t.episode_stats()[0].3, 60);
    assert_eq!(t.episode_stats_by_robot().len(), 4);
}

#[test]
fn joiner_feeds_trainer_end_to_end() {
    use ward_learner::{CommandSample, RewardJoiner, Step};
    let mut j = RewardJoiner::default_config();
    let mut t = Trainer::new(LearnerConfig {
        warmup_transitions: 10,
        ..small_cfg()
    })
    .unwrap();
    let mut out = Vec::new();
    for k in 0..200u64 {
        let ts = k as f64 * 0.5;
        let v = (ts * 0.1).sin().abs() * 0.8;
        j.push_steps(&[Step {
            robot: "r".into(),
            episode: k / 100,
            index: k % 100,
            t_s: ts,
            state: vec![v as f32, 0.0, 0.0],
            action: vec![0.1],
            v_mps: v,
            done: k % 100 == 99,
        }]);
        // The command for t arrives 30 s (60 steps) later.
        if k >= 60 {
            let ti = (k - 60) as f64 * 0.5;
            j.push_commands(&[CommandSample {
                robot: "r".into(),
                issued_at_s: ti,
                v_mps: 0.5,
            }]);
        }
        j.drain_ready(&mut out);
        t.ingest(&out);
        out.clear();
        t.train(10);
    }
    assert_eq!(j.stats().emitted, 200 - 61);
    assert_eq!(t.ingest_stats().transitions, 139);
    assert!(t.total_updates() > 100);
    assert_eq!(t.episode_stats().iter().map(|e| e.3).sum::<u64>(), 139);
}
