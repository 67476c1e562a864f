//! The learning loop end to end, in-process: the `ddpg` robot drives on its
//! SPID fallback while it has no policy, streams experience; the learner
//! joins it with the late operator commands, trains, publishes weights; the
//! robot validates them (sealed by the learner key it pins, among the rest)
//! and swaps them in between ticks, and drives on them.

use std::sync::{Arc, Mutex};

use ward_learner::{LearnerConfig, LearnerTask, LearnerTaskConfig};
use ward_nav::Mission;
use ward_proto::{decode, ControllerKind, Keys, Telemetry};
use ward_runtime::{Outbox, Task, TaskId};
use ward_tests::{id, scenario};

struct Versions {
    id: TaskId,
    key: String,
    seen: Arc<Mutex<Vec<(f64, Option<u64>)>>>,
}

impl Task for Versions {
    fn id(&self) -> &TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        vec![self.key.clone()]
    }
    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
        if let Ok(e) = decode::<Telemetry>(key, payload) {
            if let Ok(mut s) = self.seen.lock() {
                s.push((e.body.t_s, e.body.policy_version));
            }
        }
    }
}

#[test]
fn learner_streams_weights_the_robot_validates_and_uses() {
    let mission = Mission::embedded_ward();
    let sc = scenario(11, ControllerKind::Ddpg, 30.0, 240.0);
    let tasks = sc.build(mission).expect("tasks");
    let mut lc = LearnerConfig::paper(
        ward_robot_agent::ddpg::OBS_LAYOUT,
        ward_robot_agent::ddpg::STATE_DIM,
        ward_robot_agent::ddpg::ACTION_DIM,
    );
    lc.warmup_transitions = 100;
    lc.publish_every_updates = 50;
    let learner = LearnerTask::new(LearnerTaskConfig {
        site: id("gh1"),
        instance: id("main"),
        learner: lc,
        checkpoint: None,
        seed: None,
        checkpoint_every_updates: 1000,
        checkpoint_every_batches: 6,
        max_updates_per_batch: 50,
        // The trial's keys: its robot trusts this learner, and it the robot.
        key: Some(sc.trust.learner_key()),
        robots: sc.trust.trusted_robots(std::slice::from_ref(&sc.robot)),
        rollout: None,
    })
    .expect("learner");
    let published = learner.published.clone();
    let lost = learner.streams().missing.clone();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let keys = Keys::new(id("gh1"));
    let mut bus = tasks.into_bus();
    bus.add(Box::new(learner));
    bus.add(Box::new(Versions {
        id: TaskId::new("probe", "p").expect("id"),
        key: keys.robot_telemetry(&id("r1")),
        seen: seen.clone(),
    }));
    bus.start();
    bus.run();
    let seen = seen.lock().expect("seen").clone();
    assert!(
        published.get() >= 2,
        "learner published {} policies",
        published.get()
    );
    assert_eq!(lost.get(), 0, "experience batches lost in-process");
    // Before the first policy the robot ran its fallback (no version) ...
    assert_eq!(seen.first().map(|s| s.1), Some(None));
    // ... the commands are 30 s late, so no reward (and no policy) exists before ~30 s ...
    let first = seen
        .iter()
        .find(|s| s.1.is_some())
        .expect("a policy was put in use");
    assert!(
        first.0 > 30.0,
        "policy in use at {:.1} s, before any late command could reward",
        first.0
    );
    // ... and versions in use only ever increase.
    let versions: Vec<u64> = seen.iter().filter_map(|s| s.1).collect();
    assert!(
        versions.windows(2).all(|w| w[0] <= w[1]),
        "policy version went backwards"
    );
    assert!(
        versions.last().copied().unwrap_or(0) >= 2,
        "robot never moved to a newer policy"
    );
}
