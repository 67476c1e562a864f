//! The learner task takes experience only in its own observation layout: a
//! batch in another one is acknowledged (resending cannot mend it) and counted,
//! never trained on; a checkpoint of another layout is refused at start. And
//! only under its own robot's seal, tied to its stream and number.
mod common;

use ward_learner::{LearnerTask, LearnerTaskConfig};
use ward_proto::{
    decode, encode, experience_bound, ExperienceAck, ExperienceBatch, ExperienceStep, Id, Keys,
    RejectReason, SealKey,
};
use ward_runtime::{Outbox, Task};

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

fn task_cfg() -> LearnerTaskConfig {
    LearnerTaskConfig {
        site: id("gh1"),
        instance: id("main"),
        learner: common::small_cfg(),
        checkpoint: None,
        seed: None,
        checkpoint_every_updates: 1_000,
        max_updates_per_batch: 10,
        checkpoint_every_batches: 1_000,
        key: None,
        robots: [(id("r1"), robot_key().public())].into(),
        rollout: None,
    }
}

fn robot_key() -> SealKey {
    SealKey::from_secret([31; 32])
}

/// `b` sealed by `k` as number `seq` of stream `src`, in its envelope.
fn sealed(k: &SealKey, src: &str, seq: u64, mut b: ExperienceBatch) -> Vec<u8> {
    k.seal_bound(&mut b, [seq as u8; 16], &experience_bound(src, seq));
    encode(src, seq, 1.0 + seq as f64, &b)
}

fn batch(layout: &str) -> ExperienceBatch {
    ExperienceBatch {
        robot: id("r1"),
        obs_layout: layout.into(),
        episode: 0,
        steps: (0..4)
            .map(|i| ExperienceStep {
                index: i,
                t_s: 0.5 * i as f64,
                state: vec![0.1, 0.2, 0.3],
                action: vec![0.0],
                v_mps: 0.5,
                done: false,
            })
            .collect(),
        commands: Vec::new(),
        seal: None,
    }
}

fn acks(out: &mut Outbox) -> Vec<ExperienceAck> {
    out.drain()
        .filter(|o| o.key.contains("/ack/"))
        .map(|o| {
            decode::<ExperienceAck>(&o.key, &o.payload)
                .expect("ack")
                .body
        })
        .collect()
}

#[test]
fn experience_in_another_layout_is_acknowledged_counted_and_not_trained_on() {
    let mut task = LearnerTask::new(task_cfg()).expect("learner");
    let key = Keys::new(id("gh1")).robot_experience(&id("r1"));
    let mut out = Outbox::new(task.id());

    let other = sealed(&robot_key(), "robot-agent/r1", 0, batch("test-obs-v0"));
    task.on_message(&key, &other, &mut out);
    assert_eq!(task.wrong_layout.get(), 1);
    assert_eq!(task.batches.get(), 0, "not trained on");
    assert_eq!(task.rejections.get(RejectReason::WrongShape), 1);
    let a = acks(&mut out);
    assert_eq!(
        a.last().map(|a| a.received_next_seq),
        Some(1),
        "acknowledged, so the robot does not resend it forever: {a:?}"
    );

    let own = sealed(&robot_key(), "robot-agent/r1", 1, batch(common::LAYOUT));
    task.on_message(&key, &own, &mut out);
    assert_eq!(
        task.batches.get(),
        1,
        "the stream goes on in the right layout"
    );
    assert_eq!(task.wrong_layout.get(), 1);
}

#[test]
fn a_checkpoint_of_another_layout_is_refused_at_start() {
    let dir = std::env::temp_dir().join(format!("ward-learner-task-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("learner.ckpt");
    let mut other = common::small_cfg();
    other.obs_layout = "test-obs-v0".into();
    let t = ward_learner::Trainer::new(other).expect("trainer");
    ward_learner::save(&t, &path).expect("save");

    let mut cfg = task_cfg();
    cfg.checkpoint = Some(path);
    let e = LearnerTask::new(cfg).err().expect("refused");
    let msg = e.to_string();
    assert!(
        msg.contains("test-obs-v0") && msg.contains(common::LAYOUT),
        "names both layouts: {msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn experience_is_taken_only_under_its_own_robots_seal_for_its_number() {
    let mut cfg = task_cfg();
    let r2 = SealKey::from_secret([32; 32]);
    cfg.robots.insert(id("r2"), r2.public());
    let mut task = LearnerTask::new(cfg).expect("learner");
    let key = Keys::new(id("gh1")).robot_experience(&id("r1"));
    let mut out = Outbox::new(task.id());
    let src = "robot-agent/r1";
    let refused = |task: &LearnerTask| task.rejections.get(RejectReason::Unauthorized);
    // Unsealed; sealed by another robot's key; by a key nobody pinned.
    task.on_message(&key, &encode(src, 0, 1.0, &batch(common::LAYOUT)), &mut out);
    task.on_message(&key, &sealed(&r2, src, 0, batch(common::LAYOUT)), &mut out);
    let rogue = SealKey::from_secret([33; 32]);
    task.on_message(
        &key,
        &sealed(&rogue, src, 0, batch(common::LAYOUT)),
        &mut out,
    );
    assert_eq!((refused(&task), task.batches.get()), (3, 0));
    assert!(acks(&mut out).is_empty(), "a refused batch moves no stream");
    // The robot's own: taken. Its seal replayed under the next number: refused.
    let good = sealed(&robot_key(), src, 0, batch(common::LAYOUT));
    task.on_message(&key, &good, &mut out);
    assert_eq!(task.batches.get(), 1);
    let env = decode::<ExperienceBatch>(&key, &good).expect("decode");
    let replayed = encode(src, 1, 2.0, &env.body);
    task.on_message(&key, &replayed, &mut out);
    assert_eq!((refused(&task), task.batches.get()), (4, 1));
}
