//! Shared control driven tick by tick against scripted hands and models.

use super::*;

fn cmd(issued_at_s: f64, v_mps: f64) -> CommandSample {
    CommandSample { issued_at_s, v_mps }
}

/// `ticks` of 0.1 s from `t0`: the model says `model(t)`, the operator
/// asks `hand(t)`, received `delay_s` late.
fn drive(
    s: &mut SharedControl,
    t0: f64,
    ticks: u32,
    delay_s: f64,
    model: impl Fn(f64) -> f64,
    hand: impl Fn(f64) -> f64,
) -> Vec<f64> {
    let mut out = Vec::new();
    let mut sent = t0 - delay_s;
    for k in 0..ticks {
        let t = t0 + f64::from(k) * 0.1;
        while sent <= t - delay_s + 1e-9 {
            s.on_command(cmd(sent, hand(sent)));
            sent += 0.1;
        }
        s.on_tick_start(t);
        out.push(s.reference(t, model(t)));
    }
    out
}

/// A hand that wanders slowly around the plan (reactions the robot cannot see).
fn wandering(t: f64) -> f64 {
    0.6 + 0.25 * (t / 7.0).sin()
}

#[test]
fn a_slowly_wandering_hand_is_followed_when_fresh_and_left_when_late() {
    let mut fresh = SharedControl::default();
    let v = drive(&mut fresh, 0.0, 2000, 0.3, |_| 0.6, wandering);
    let j = fresh.judgement().expect("judged");
    assert!(j.samples >= JUDGE_MIN_SAMPLES, "{j:?}");
    assert!(j.follow_miss < j.model_miss, "{j:?}");
    assert!(fresh.follows());
    let t = 199.9;
    assert!(
        (v[1999] - wandering(t - 0.3)).abs() < 0.011,
        "the command drives: {}",
        v[1999]
    );
    // At 20 s the same hand is better guessed by the model.
    let mut late = SharedControl::default();
    let v = drive(&mut late, 0.0, 2000, 20.0, |_| 0.6, wandering);
    let j = late.judgement().expect("judged");
    assert!(j.model_miss < j.follow_miss, "{j:?}");
    assert!(!late.follows());
    assert_eq!(v[1999], 0.6, "the model drives");
}

/// The model's timing with the operator's own level: a triangle wave
/// between 0.3 and 0.9 m/s, ramped at 0.4 m/s².
fn ramps(t: f64) -> f64 {
    let phase = (t % 3.0) / 3.0;
    0.3 + 1.2 * if phase < 0.5 { phase } else { 1.0 - phase }
}

#[test]
fn a_hand_that_keeps_the_models_timing_at_its_own_level_is_the_corrected_model() {
    // The operator ramps when the model does, 0.15 m/s faster throughout:
    // 1 s late the command misses on every ramp, the model everywhere.
    let mut s = SharedControl::default();
    let v = drive(&mut s, 0.0, 2000, 1.0, ramps, |t| ramps(t) + 0.15);
    let j = s.judgement().expect("judged");
    assert!(j.samples >= JUDGE_MIN_SAMPLES, "{j:?}");
    assert!(j.corrected_miss < 0.02, "{j:?}");
    assert!(j.follow_miss > 0.5 && j.model_miss > 0.9, "{j:?}");
    assert_eq!(s.driver(), Driver::Corrected);
    assert!(!s.follows());
    let t = 199.9;
    assert!(
        // Within one tick of the model's log (0.04 m/s on a ramp).
        (v[1999] - (ramps(t) + 0.15)).abs() < 0.045,
        "the model now plus the residual: {} against {}",
        v[1999],
        ramps(t) + 0.15
    );
    // Past the follow cap, the residual of a late command does not drive either.
    let mut late = SharedControl::default();
    let v = drive(&mut late, 0.0, 2000, 6.0, ramps, |t| ramps(t) + 0.15);
    assert_eq!(late.driver(), Driver::Model);
    assert_eq!(v[1999], ramps(199.9));
}

#[test]
fn without_history_a_fresh_command_drives_and_a_late_one_does_not() {
    let mut s = SharedControl::default();
    s.on_tick_start(0.0);
    assert!(!s.follows(), "no command: the model");
    assert_eq!(s.reference(0.0, 0.4), 0.4);
    s.on_command(cmd(0.0, 0.2));
    s.on_tick_start(0.5);
    assert!(s.follows() && s.judgement().is_none_or(|j| j.samples < JUDGE_MIN_SAMPLES));
    assert_eq!(s.reference(0.5, 0.4), 0.2);
    // A setpoint held on the dashboard ages, but the link is fast: it drives on.
    s.on_tick_start(5.0);
    assert!(s.follows(), "held setpoint, 0.5 s uplink");
    assert_eq!(s.reference(5.0, 0.4), 0.2);
    // A command that arrives 5 s late does not drive.
    s.on_command(cmd(4.0, 0.3));
    s.on_tick_start(9.0);
    assert_eq!(s.uplink_s(), Some(5.0));
    assert!(!s.follows(), "5 s late: the model");
    assert_eq!(s.reference(9.0, 0.4), 0.4);
}

#[test]
fn a_new_operator_is_judged_afresh() {
    // The first operator's hand is judged late (the model drives)...
    let mut s = SharedControl::default();
    drive(
        &mut s,
        0.0,
        2000,
        0.5,
        |_| 0.6,
        |t| if (t / 3.0).sin() > 0.0 { 0.9 } else { 0.2 },
    );
    let j = s.judgement().expect("judged");
    assert!(j.samples >= JUDGE_MIN_SAMPLES, "{j:?}");
    // ...then a dashboard user takes over and sets 0.3 m/s once.
    s.new_operator();
    s.on_command(cmd(200.0, 0.3));
    s.on_tick_start(200.5);
    assert!(s.follows(), "a fresh command of a new operator drives");
    assert_eq!(s.reference(200.5, 0.6), 0.3);
    s.on_tick_start(260.0);
    assert!(s.follows(), "and their setpoint holds: {:?}", s.judgement());
    assert_eq!(s.reference(260.0, 0.6), 0.3);
}

#[test]
fn following_is_capped_by_the_uplink_delay() {
    // A hand that holds each setpoint for minutes would be judged best
    // followed even 30 s late; the cap keeps a 30 s old command off the wheels.
    let mut s = SharedControl::default();
    let v = drive(
        &mut s,
        0.0,
        3000,
        30.0,
        |_| 0.8,
        |t| if t < 150.0 { 0.3 } else { 0.5 },
    );
    let j = s.judgement().expect("judged");
    assert!(j.follow_miss < j.model_miss, "{j:?}");
    assert!(!s.follows());
    assert_eq!(v[2999], 0.8);
}

#[test]
fn old_bad_and_backward_input_changes_nothing() {
    let mut s = SharedControl::default();
    s.on_command(cmd(1.0, 0.3));
    s.on_command(cmd(0.5, 5.0));
    s.on_command(cmd(f64::NAN, 5.0));
    s.on_command(cmd(2.0, f64::INFINITY));
    assert_eq!(s.delay_s(1.5), Some(0.5), "the newest is still 1.0");
    s.on_tick_start(1.5);
    assert_eq!(s.reference(1.5, 0.4), 0.3);
    s.on_tick_start(f64::NAN);
    assert!(s.follows());
    // A clock that goes back is a new world.
    s.on_tick_start(0.0);
    assert_eq!(s.delay_s(0.0), None);
    assert!(!s.follows());
}
