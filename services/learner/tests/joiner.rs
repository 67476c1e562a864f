use ward_learner::{reward, CommandSample, JoinerConfig, Ready, RewardConfig, RewardJoiner, Step};

fn step(robot: &str, episode: u64, index: u64, t_s: f64, v_mps: f64, done: bool) -> Step {
    Step {
        robot: robot.into(),
        episode,
        index,
        t_s,
        state: vec![v_mps as f32, t_s as f32, episode as f32],
        action: vec![index as f32 / 100.0],
        v_mps,
        done,
    }
}
fn cmd(robot: &str, t: f64, v: f64) -> CommandSample {
    CommandSample {
        robot: robot.into(),
        issued_at_s: t,
        v_mps: v,
    }
}
fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}
fn drain(j: &mut RewardJoiner) -> Vec<Ready> {
    let mut out = Vec::new();
    j.drain_ready(&mut out);
    out
}
/// Steps of one episode at 0.5 s, speeds 0, 0.1, 0.2, 0.3 m/s.
fn four_steps(robot: &str) -> Vec<Step> {
    (0..4)
        .map(|i| step(robot, 1, i, i as f64 * 0.5, i as f64 * 0.1, false))
        .collect()
}

#[test]
fn reward_values() {
    let c = RewardConfig::default();
    assert_eq!(reward(0.5, 0.5, &c), 0.0);
    assert!(close(reward(0.55, 0.5, &c), -0.5)); // 5 cm/s → −0.5
    assert!(close(reward(0.6, 0.5, &c), -1.0)); // 10 cm/s: at the threshold, no penalty
    assert!(close(reward(0.3, 0.5, &c), -3.0)); // 20 cm/s → −2 − 1
    assert!(close(reward(0.5, 0.3, &c), -3.0)); // symmetric
    assert!(close(reward(-0.1, 0.0, &c), -1.0)); // reversing counts as |diff|
    let c2 = RewardConfig {
        scale_cmps: 20.0,
        error_threshold_cmps: 5.0,
        error_penalty: 0.5,
    };
    assert!(close(reward(0.6, 0.5, &c2), -1.0)); // −0.5 − 0.5
}

#[test]
fn steps_before_commands() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&four_steps("r1"));
    assert!(drain(&mut j).is_empty());
    // Covers t1 = 0.5 only: step 0 ready, step 1 (needs t2 = 1.0) waits.
    j.push_commands(&[cmd("r1", 0.0, 0.0), cmd("r1", 0.6, 0.2)]);
    let out = drain(&mut j);
    assert_eq!(out.len(), 1);
    let r0 = &out[0];
    assert_eq!((r0.episode, r0.index, r0.done), (1, 0, false));
    assert_eq!(r0.s2, four_steps("r1")[1].state);
    assert_eq!(r0.a, vec![0.0]);
    // v1 = 0.1 vs v_ref(0.5) = 0 (the command of t=0): 10 cm/s → −1.
    assert!(close(r0.r, -1.0), "{}", r0.r);
    assert_eq!(r0.v_cmps, 0.0);
    j.push_commands(&[cmd("r1", 1.5, 0.3)]);
    let out = drain(&mut j);
    // step 1: v2 = 0.2 vs v_ref(1.0) = 0.2 (t=0.6); step 2: v3 = 0.3 vs v_ref(1.5) = 0.3.
    assert_eq!(out.iter().map(|r| r.index).collect::<Vec<_>>(), vec![1, 2]);
    assert!(out.iter().all(|r| close(r.r, 0.0)));
    assert!(close(out[0].v_cmps, 10.0));
    // Step 3 waits for step 4.
    assert_eq!(j.pending_steps(), 1);
    assert_eq!(j.stats().emitted, 3);
}

#[test]
fn commands_before_steps_same_result() {
    let cmds = [
        cmd("r1", 0.0, 0.0),
        cmd("r1", 0.6, 0.2),
        cmd("r1", 1.5, 0.3),
    ];
    let mut a = RewardJoiner::default_config();
    a.push_commands(&cmds);
    a.push_steps(&four_steps("r1"));
    let out_a = drain(&mut a);
    let mut b = RewardJoiner::default_config();
    b.push_steps(&four_steps("r1"));
    drain(&mut b);
    b.push_commands(&cmds);
    let mut out_b = Vec::new();
    b.drain_ready(&mut out_b);
    assert_eq!(out_a.len(), 3);
    assert_eq!(
        out_a.iter().map(|r| (r.index, r.r)).collect::<Vec<_>>(),
        out_b.iter().map(|r| (r.index, r.r)).collect::<Vec<_>>()
    );
}

#[test]
fn no_command_before_first_step_means_stop() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&[
        step("r", 0, 0, 10.0, 0.0, false),
        step("r", 0, 1, 10.5, 0.2, false),
    ]);
    j.push_commands(&[cmd("r", 11.0, 0.5)]);
    let out = drain(&mut j);
    assert_eq!(out.len(), 1);
    assert!(close(out[0].r, -3.0)); // v_ref(10.5) = 0 (no command yet) vs 0.2 m/s
}

#[test]
fn duplicates_and_overlaps() {
    let mut j = RewardJoiner::default_config();
    let s = four_steps("r1");
    j.push_steps(&s[..3]);
    j.push_steps(&s[1..]); // overlap: 1, 2 again
    j.push_commands(&[cmd("r1", 0.0, 0.0), cmd("r1", 0.6, 0.2)]);
    j.push_commands(&[cmd("r1", 0.6, 0.2), cmd("r1", 1.5, 0.3)]); // overlap
    j.push_commands(&[cmd("r1", 0.0, 0.0)]); // old repeat
    let out = drain(&mut j);
    assert_eq!(
        out.iter().map(|r| r.index).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
    let st = j.stats();
    assert_eq!((st.duplicate_steps, st.duplicate_commands), (2, 2));
    // Re-delivery of already processed steps is ignored, never re-emitted.
    j.push_steps(&s);
    assert!(drain(&mut j).is_empty());
    assert_eq!(j.stats().duplicate_steps, 2 + 4);
    assert_eq!(j.stats().emitted, 3);
}

#[test]
fn out_of_order_commands_are_sorted() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&four_steps("r1"));
    j.push_commands(&[
        cmd("r1", 1.5, 0.3),
        cmd("r1", 0.0, 0.0),
        cmd("r1", 0.6, 0.2),
    ]);
    let out = drain(&mut j);
    assert_eq!(out.iter().map(|r| r.r).collect::<Vec<_>>().len(), 3);
    assert!(close(out[0].r, -1.0) && close(out[1].r, 0.0) && close(out[2].r, 0.0));
}

#[test]
fn episode_end_and_next_episode() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&[
        step("r", 1, 0, 0.0, 0.0, false),
        step("r", 1, 1, 0.5, 0.1, true), // terminal
        step("r", 2, 0, 1.0, 0.0, false),
        step("r", 2, 1, 1.5, 0.0, false),
    ]);
    j.push_commands(&[cmd("r", 0.0, 0.1), cmd("r", 2.0, 0.0)]);
    let out = drain(&mut j);
    assert_eq!(
        out.iter()
            .map(|r| (r.episode, r.index, r.done))
            .collect::<Vec<_>>(),
        vec![(1, 0, false), (1, 1, true), (2, 0, false)]
    );
    let end = &out[1];
    assert_eq!(end.s2, end.s); // terminal: s' = s
    assert!(close(end.r, 0.0)); // v = 0.1 vs v_ref(0.5) = 0.1
    assert!(close(out[2].r, -1.0)); // v(1.5) = 0 vs v_ref(1.5) = 0.1
    assert_eq!(j.stats().dropped_gap, 0);
}

#[test]
fn index_gap_and_episode_jump_are_dropped() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&[
        step("r", 1, 0, 0.0, 0.0, false),
        step("r", 1, 1, 0.5, 0.0, false), // successor 2 lost
        step("r", 1, 3, 1.5, 0.0, false),
        step("r", 1, 4, 2.0, 0.0, false), // episode 1 ends without done
        step("r", 2, 0, 2.5, 0.0, false),
        step("r", 2, 1, 3.0, 0.0, false),
    ]);
    j.push_commands(&[cmd("r", 0.0, 0.0), cmd("r", 5.0, 0.0)]);
    let out = drain(&mut j);
    assert_eq!(
        out.iter().map(|r| (r.episode, r.index)).collect::<Vec<_>>(),
        vec![(1, 0), (1, 3), (2, 0)]
    );
    assert_eq!(j.stats().dropped_gap, 2); // (1,1) and (1,4)
    assert_eq!(j.pending_steps(), 1);
}

#[test]
fn max_wait_prunes_steps_and_commands_stay_bounded() {
    let mut j = RewardJoiner::new(JoinerConfig {
        max_wait_s: 120.0,
        ..JoinerConfig::default()
    });
    // 150 s of steps and no commands at all: everything older than 120 s is dropped.
    let steps: Vec<Step> = (0..300)
        .map(|i| step("r", 0, i, i as f64 * 0.5, 0.0, false))
        .collect();
    j.push_steps(&steps);
    assert!(drain(&mut j).is_empty());
    // newest t = 149.5: steps with t < 29.5 (indices 0..59) are stale.
    assert_eq!(j.stats().dropped_stale, 59);
    assert_eq!(j.pending_steps(), 300 - 59);
    // Commands arrive (30 s late): old ones are pruned once no step needs them.
    let cmds: Vec<CommandSample> = (0..=600).map(|i| cmd("r", i as f64 * 0.25, 0.0)).collect();
    j.push_commands(&cmds);
    let out = drain(&mut j);
    assert_eq!(out.len(), 300 - 59 - 1);
    assert_eq!(out[0].index, 59);
    assert!(
        j.stored_commands() <= 3,
        "{} commands kept",
        j.stored_commands()
    );
    // Hard cap on commands of a robot that never streams steps.
    let mut k = RewardJoiner::new(JoinerConfig {
        max_commands: 100,
        ..JoinerConfig::default()
    });
    let cmds: Vec<CommandSample> = (0..1000).map(|i| cmd("x", i as f64, 0.0)).collect();
    k.push_commands(&cmds);
    drain(&mut k);
    assert_eq!(k.stored_commands(), 100);
    assert_eq!(k.stats().dropped_overflow, 900);
}

#[test]
fn robots_are_independent_and_bad_input_counted() {
    let mut j = RewardJoiner::default_config();
    j.push_steps(&four_steps("a"));
    j.push_steps(&four_steps("b"));
    j.push_commands(&[cmd("a", 0.0, 0.0), cmd("a", 2.0, 0.0)]);
    let out = drain(&mut j);
    assert_eq!(out.len(), 3);
    assert!(out.iter().all(|r| r.robot == "a"));
    let mut bad = step("b", 1, 9, f64::NAN, 0.0, false);
    j.push_steps(&[bad.clone()]);
    bad.t_s = 9.0;
    bad.state[0] = f32::INFINITY;
    j.push_steps(&[bad]);
    j.push_commands(&[cmd("b", f64::NAN, 0.0)]);
    assert_eq!(j.stats().rejected, 3);
}
