//! The learned controller end to end, in-process: `ddpg` trained online in the loop (learner
//! and robot agent as deployed, the paper's exploration and replay weighting)
//! for 30 episodes, then evaluated beside `spid` on the same unseen seeds.

use ward::eval::{self, EvalConfig};
use ward::train::{self, TrainConfig};
use ward_proto::ControllerKind;
use ward_sim::DelayProfile;

#[test]
fn trained_ddpg_tracks_the_operator_better_than_spid() {
    let delay = DelayProfile::constant(30.0);
    let cfg = TrainConfig::paper(30, delay.clone());
    let (rep, policy) = train::train(&cfg).expect("training runs");
    assert_eq!(
        rep.training_episodes, 30,
        "stopped after the asked episodes"
    );
    assert_eq!(rep.lost_batches, 0, "no experience batch lost on the bus");
    assert_eq!(rep.collisions, 0, "no collision while exploring");
    assert!(rep.policies_published > 10, "the learner streamed policies");
    assert!(
        rep.episodes
            .iter()
            .all(|e| e.avg_reward.is_finite() && e.transitions > 0),
        "every episode has reward statistics"
    );
    let policy = policy.expect("a policy was published");

    let r = eval::run(&EvalConfig {
        world: cfg.world.clone(),
        trials: 2,
        first_seed: 1,
        delay,
        controllers: vec![ControllerKind::Spid, ControllerKind::Ddpg],
        duration_s: 900.0,
        threads: 2,
        progress: false,
        spid: ward_robot_agent::tuned_spid_gains(),
        trace_dir: None,
        train: None,
        train_seeds: Vec::new(),
        replay_study: false,
        noise_study: Vec::new(),
        plots_dir: None,
        policy: Some(policy),
        operator: Default::default(),
        separation: false,
        robots: None,
    })
    .expect("evaluation runs");
    let spid = &r.controllers["spid"];
    let ddpg = &r.controllers["ddpg"];
    eprintln!(
        "spid n_error {} mean {:.3} std {:.3} goals {}; ddpg n_error {} mean {:.3} std {:.3} goals {}",
        spid.n_error, spid.mean_abs_diff, spid.std_diff, spid.goals_reached,
        ddpg.n_error, ddpg.mean_abs_diff, ddpg.std_diff, ddpg.goals_reached
    );
    assert_eq!(ddpg.collisions, 0);
    assert!(
        ddpg.goals_reached >= 2,
        "the learned policy drives the mission"
    );
    assert!(
        ddpg.mean_abs_diff < spid.mean_abs_diff,
        "ddpg mean |diff| {:.3} not below spid's {:.3}",
        ddpg.mean_abs_diff,
        spid.mean_abs_diff
    );
    assert!(
        ddpg.n_error < spid.n_error,
        "ddpg makes fewer control errors"
    );
}
