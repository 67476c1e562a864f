//! The learner's staged rollout on the bus: a new version goes to the
//! canary alone; once the canary has driven it for the watch without its
//! tracking error regressing, it goes to the rest of the fleet; a version
//! that makes the canary track worse is rolled back (the fleet's weights
//! again, under a new version) and never offered again.
mod common;

use ward_learner::{LearnerTask, LearnerTaskConfig, RolloutConfig};
use ward_proto::{
    decode, encode, experience_bound, CommandSample, ControllerKind, ExperienceBatch,
    ExperienceStep, Goal, Id, Keys, LastCommand, Mode, PolicyUpdate, Pose2, RolloutStep,
    RolloutStepKind, SafetyLimit, SealKey, Telemetry,
};
use ward_runtime::{Outbox, Task};

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

fn robot_key() -> SealKey {
    SealKey::from_secret([31; 32])
}

fn learner() -> LearnerTask {
    LearnerTask::new(LearnerTaskConfig {
        site: id("gh1"),
        instance: id("main"),
        learner: common::small_cfg(),
        checkpoint: None,
        seed: None,
        checkpoint_every_updates: 1_000,
        max_updates_per_batch: 10,
        checkpoint_every_batches: 1_000,
        key: None,
        robots: ["r1", "r2", "r3"]
            .map(|r| (id(r), robot_key().public()))
            .into(),
        rollout: Some(RolloutConfig {
            watch_s: 20.0,
            min_joined: 20,
            ..RolloutConfig::new("r1")
        }),
    })
    .expect("learner")
}

fn telemetry(t_s: f64, v_mps: f64, policy_version: Option<u64>) -> Telemetry {
    Telemetry {
        robot: id("r1"),
        tick: (t_s * 10.0) as u64,
        t_s,
        pose: Pose2::default(),
        v_mps,
        v_target_mps: v_mps,
        v_plan_mps: 0.5,
        controller: ControllerKind::Ddpg,
        mode: Mode::Assisted,
        goal: Goal::B,
        route_s_m: 10.0,
        route_len_m: 95.0,
        last_cmd: Some(LastCommand {
            v_mps: 0.5,
            issued_at_s: t_s,
            age_s: 0.0,
        }),
        estop: false,
        safety: SafetyLimit::None,
        policy_version,
        cmd_gaps: 0,
        rejected: 0,
        arbitration: None,
        run_started_s: 0.0,
    }
}

/// The canary drives for `until_s`: the operator asks 0.5 m/s throughout;
/// the robot drives `v_on_candidate` once it has taken the version on trial
/// (it takes every version offered to it at once), 0.5 m/s before. Returns
/// every policy the learner published (time, update) and every rollout step
/// it published.
fn drive(
    t: &mut LearnerTask,
    until_s: f64,
    v_on_candidate: f64,
) -> (Vec<(f64, PolicyUpdate)>, Vec<RolloutStep>) {
    let keys = Keys::new(id("gh1"));
    let (k_exp, k_tel, k_pol) = (
        keys.robot_experience(&id("r1")),
        keys.robot_telemetry(&id("r1")),
        keys.learner_policy(),
    );
    let mut out = Outbox::new(t.id());
    let mut published = Vec::new();
    let mut steps = Vec::new();
    let k_rollout = keys.learner_rollout();
    let mut driving: Option<u64> = None;
    let (mut seq, mut index) = (0u64, 0u64);
    let mut step_t = 0.0;
    while step_t < until_s {
        let v = if driving.is_some_and(|d| Some(d) == t.rollout_state().and_then(|s| s.1)) {
            v_on_candidate
        } else {
            0.5
        };
        // A batch of four 0.5 s steps, with the operator's commands for them.
        let mut b = ExperienceBatch {
            robot: id("r1"),
            obs_layout: common::LAYOUT.into(),
            episode: 0,
            steps: Vec::new(),
            commands: Vec::new(),
            seal: None,
        };
        for _ in 0..4 {
            b.steps.push(ExperienceStep {
                index,
                t_s: step_t,
                state: vec![0.1, 0.2, v as f32],
                action: vec![0.0],
                v_mps: v,
                done: false,
            });
            b.commands.push(CommandSample {
                issued_at_s: step_t,
                v_mps: 0.5,
            });
            index += 1;
            step_t += 0.5;
        }
        let src = "robot-agent/r1";
        robot_key().seal_bound(&mut b, [seq as u8; 16], &experience_bound(src, seq));
        t.on_message(&k_exp, &encode(src, seq, step_t, &b), &mut out);
        seq += 1;
        for k in 0..4 {
            let ts = step_t - 2.0 + 0.5 * f64::from(k);
            let tel = telemetry(ts, v, driving);
            t.on_message(
                &k_tel,
                &encode("robot-agent/r1", ts as u64, ts, &tel),
                &mut out,
            );
        }
        for o in out.drain() {
            if o.key == k_rollout {
                steps.push(
                    decode::<RolloutStep>(&o.key, &o.payload)
                        .expect("step")
                        .body,
                );
                continue;
            }
            if o.key != k_pol {
                continue;
            }
            let u = decode::<PolicyUpdate>(&o.key, &o.payload)
                .expect("policy")
                .body;
            if u.to.is_empty() || u.to.contains(&id("r1")) {
                driving = Some(u.version);
            }
            published.push((step_t, u));
        }
    }
    (published, steps)
}

#[test]
fn a_version_that_holds_up_reaches_the_canary_first_then_the_rest() {
    let mut t = learner();
    let (published, steps) = drive(&mut t, 200.0, 0.5);
    let first = &published.first().expect("the learner published").1;
    assert_eq!(
        first.to,
        [id("r1")],
        "the first version goes to the canary alone"
    );
    let promoted = published
        .iter()
        .find(|(_, u)| u.to == [id("r2"), id("r3")])
        .expect("promoted to the rest");
    assert_eq!(promoted.1.version, first.version);
    assert!(
        published.iter().all(|(_, u)| !u.to.is_empty()),
        "no version goes to everyone at once"
    );
    let kinds: Vec<&str> = t.rollout_log().iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(&kinds[..3], ["offered", "in_use", "promoted"], "{kinds:?}");
    // Each step also went out on the bus, for the dashboard and the audit trail.
    let on_bus: Vec<(u64, RolloutStepKind)> = steps.iter().map(|s| (s.version, s.step)).collect();
    let logged: Vec<(u64, RolloutStepKind)> = t
        .rollout_log()
        .iter()
        .map(|e| (e.version, e.kind))
        .collect();
    assert_eq!(on_bus, logged);
    let promoted_step = steps
        .iter()
        .find(|s| s.step == RolloutStepKind::Promoted)
        .expect("promotion on the bus");
    assert_eq!(promoted_step.fleet_version, Some(first.version));
    assert_eq!(promoted_step.canary, id("r1"));
    assert!(t.rollout_state().and_then(|s| s.0) >= Some(first.version));
}

#[test]
fn a_version_that_tracks_worse_is_rolled_back_and_never_offered_again() {
    let mut t = learner();
    // On the version on trial the canary drives 0.2 m/s against the 0.5 asked.
    let (published, _) = drive(&mut t, 200.0, 0.2);
    let first = &published.first().expect("the learner published").1;
    assert_eq!(first.to, [id("r1")]);
    let log = t.rollout_log();
    let rolled = log
        .iter()
        .find(|e| e.kind == ward_proto::RolloutStepKind::RolledBack)
        .unwrap_or_else(|| panic!("rolled back: {log:?}"));
    assert!(rolled.detail.contains("regression"), "{}", rolled.detail);
    assert!(
        published.iter().all(|(_, u)| u.to == [id("r1")]),
        "nothing reached the rest of the fleet"
    );
    // The rollback: the canary gets weights it drove before, as a newer version.
    let back = published
        .iter()
        .map(|(_, u)| u)
        .find(|u| u.version > rolled.version && u.params != first.params)
        .expect("a rollback version");
    assert!(back.version > rolled.version);
    assert!(
        published
            .iter()
            .filter(|(_, u)| u.version == rolled.version)
            .all(|(s, _)| *s
                <= log
                    .iter()
                    .find(|e| e.kind == ward_proto::RolloutStepKind::RolledBack)
                    .map_or(0.0, |e| e.t_s)
                    + 2.0),
        "{} was never offered again",
        rolled.version
    );
}
