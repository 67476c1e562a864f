//! The learner task takes experience only in its own observation layout: a
//! batch in another one is acknowledged (resending cannot mend it) and counted,
//! never trained on; a checkpoint of another layout is refused at start.
mod common;

use ward_learner::{LearnerTask, LearnerTaskConfig};
use ward_proto::{
    decode, encode, ExperienceAck, ExperienceBatch, ExperienceStep, Id, Keys, RejectReason,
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
    }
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

    let other = encode("robot-agent/r1", 0, 1.0, &batch("test-obs-v0"));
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

    let own = encode("robot-agent/r1", 1, 2.0, &batch(common::LAYOUT));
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
