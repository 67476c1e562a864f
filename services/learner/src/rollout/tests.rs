use super::*;

fn cfg() -> RolloutConfig {
    RolloutConfig {
        watch_s: 60.0,
        min_joined: 100,
        ..RolloutConfig::new("r1")
    }
}

/// The canary drives from `from_s` to `to_s` at 10 Hz on `version`, each
/// 0.5 s step joined with an error of `err_cmps`; the joined errors trail by
/// `lag_s` (the uplink delay). Returns the actions, with their times.
fn drive(
    r: &mut Rollout,
    from_s: f64,
    to_s: f64,
    version: Option<u64>,
    err_cmps: f64,
    lag_s: f64,
) -> Vec<(f64, Action)> {
    let mut out = Vec::new();
    let mut t = from_s;
    while t < to_s {
        r.on_telemetry(t, version, 0.8, Some(0.8), false);
        let k = (t * 10.0).round() as i64;
        if k % 5 == 0 && t - lag_s >= from_s {
            r.on_joined(t - lag_s, err_cmps);
        }
        if let Some(a) = r.poll(t) {
            out.push((t, a));
        }
        t += 0.1;
    }
    out
}

#[test]
fn a_version_that_holds_up_goes_to_the_fleet_after_the_watch() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 30.0);
    assert_eq!(r.on_version(4, 100.0), Some(Action::Offer { version: 4 }));
    let acts = drive(&mut r, 100.0, 300.0, Some(4), 4.2, 30.0);
    let (t, a) = &acts[0];
    assert_eq!(*a, Action::Promote { version: 4 });
    // Watched 60 s from 100 s, and decided once the joined errors (30 s late) covered it.
    assert!((190.0..191.0).contains(t), "promoted at {t}");
    assert_eq!(r.fleet_version(), Some(4));
    let kinds: Vec<&str> = r.drain_events().iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, ["offered", "in_use", "promoted"]);
}

#[test]
fn a_regression_rolls_the_canary_back_and_the_version_is_never_offered_again() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 30.0);
    r.on_version(4, 100.0);
    let acts = drive(&mut r, 100.0, 300.0, Some(4), 6.5, 30.0);
    match &acts[0].1 {
        Action::RollBack { version: 4, reason } => {
            assert!(reason.contains("regression"), "{reason}")
        }
        a => panic!("want a rollback, got {a:?}"),
    }
    assert_eq!(r.fleet_version(), Some(3));
    assert!(r.rejected().contains(&4));
    assert_eq!(r.on_version(4, 300.0), None, "never offered again");
    // The next version waits while the canary drives the fleet's weights for a watch.
    let t_back = acts[0].0;
    assert_eq!(r.on_version(5, t_back + 1.0), None);
    assert_eq!(r.poll(t_back + 30.0), None);
    assert_eq!(r.poll(t_back + 61.0), Some(Action::Offer { version: 5 }));
}

#[test]
fn no_version_is_offered_while_the_canary_has_no_baseline() {
    let mut r = Rollout::new(cfg(), Some(3));
    assert_eq!(r.on_version(4, 0.0), None);
    // Telemetry for five minutes, but the operator's commands never arrive: no joined steps.
    for k in 0..3000 {
        let t = f64::from(k) * 0.1;
        r.on_telemetry(t, Some(3), 0.8, Some(0.8), false);
        assert_eq!(r.poll(t), None);
    }
    assert_eq!(r.candidate(), None);
    assert_eq!(r.fleet_version(), Some(3));
}

#[test]
fn a_stall_rolls_back_before_the_watch_ends() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 0.0);
    assert_eq!(r.on_version(4, 100.0), Some(Action::Offer { version: 4 }));
    let mut acts = Vec::new();
    let mut t = 100.0;
    while t < 160.0 && acts.is_empty() {
        // The operator asks for 0.8 m/s; the canary stands.
        r.on_telemetry(t, Some(4), 0.0, Some(0.8), false);
        acts.extend(r.poll(t));
        t += 0.1;
    }
    match &acts[..] {
        [Action::RollBack { version: 4, reason }] => assert!(reason.contains("stall")),
        a => panic!("want a rollback, got {a:?}"),
    }
    assert!((130.0..131.0).contains(&t), "after the 30 s stall: {t}");
    // Standing while held on purpose (E-stop, a dwell) is no stall.
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 0.0);
    assert_eq!(r.on_version(4, 100.0), Some(Action::Offer { version: 4 }));
    for k in 0..600 {
        let t = 100.0 + f64::from(k) * 0.1;
        r.on_telemetry(t, Some(4), 0.0, Some(0.8), true);
        assert_eq!(r.poll(t), None);
    }
}

#[test]
fn a_silent_canary_restarts_the_watch_so_nothing_is_promoted_across_a_fault() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 30.0);
    r.on_version(4, 100.0);
    assert!(drive(&mut r, 100.0, 150.0, Some(4), 4.0, 30.0).is_empty());
    // A partition: nothing from the canary from 150 s to 170 s.
    let acts = drive(&mut r, 170.0, 400.0, Some(4), 4.0, 30.0);
    let (t, a) = &acts[0];
    assert_eq!(*a, Action::Promote { version: 4 });
    assert!(
        *t >= 170.0 + 60.0 + 30.0,
        "the watch began again at 170 s: promoted at {t}"
    );
    let kinds: Vec<&str> = r.drain_events().iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, ["offered", "in_use", "watch_restarted", "promoted"]);
}

#[test]
fn a_restart_of_the_canary_s_agent_restarts_the_watch_however_short_its_silence() {
    let mut r = Rollout::new(cfg(), Some(3));
    r.on_agent_run(0.0, 0.0);
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 30.0);
    r.on_version(4, 100.0);
    assert!(drive(&mut r, 100.0, 150.0, Some(4), 4.0, 30.0).is_empty());
    // Killed and back within a second (no silent gap), reporting a new run
    // (here already on the version, from its own store): watched again from
    // its first report.
    r.on_agent_run(150.0, 149.5);
    let acts = drive(&mut r, 150.0, 400.0, Some(4), 4.0, 30.0);
    let (t, a) = &acts[0];
    assert_eq!(*a, Action::Promote { version: 4 });
    assert!(
        *t >= 150.0 + 60.0 + 30.0,
        "the watch began again at 150 s: promoted at {t}"
    );
    let events = r.drain_events();
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(
        kinds,
        ["offered", "in_use", "watch_restarted", "in_use", "promoted"]
    );
    assert!(events[2].detail.contains("restarted"), "{:?}", events[2]);
    // The same run again changes nothing.
    r.on_agent_run(400.0, 149.5);
    assert!(r.drain_events().is_empty());
}

#[test]
fn an_offer_waits_for_the_canary_and_only_the_newest_version_waits_behind_it() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 0.0);
    assert_eq!(r.on_version(4, 100.0), Some(Action::Offer { version: 4 }));
    // Not in use yet: offered again after `reoffer_s`, never promoted.
    let acts = drive(&mut r, 100.0, 125.0, Some(3), 4.0, 0.0);
    assert_eq!(
        acts.iter().map(|(_, a)| a.clone()).collect::<Vec<_>>(),
        [Action::Offer { version: 4 }, Action::Offer { version: 4 }]
    );
    assert_eq!(r.on_version(5, 125.0), None);
    assert_eq!(r.on_version(6, 126.0), None);
    let acts = drive(&mut r, 126.0, 300.0, Some(4), 4.0, 0.0);
    assert_eq!(acts[0].1, Action::Promote { version: 4 });
    assert_eq!(
        acts[1].1,
        Action::Offer { version: 6 },
        "5 was overtaken by 6"
    );
}

#[test]
fn too_few_joined_steps_decide_nothing() {
    let mut r = Rollout::new(cfg(), Some(3));
    drive(&mut r, 0.0, 100.0, Some(3), 4.0, 0.0);
    assert_eq!(r.on_version(4, 100.0), Some(Action::Offer { version: 4 }));
    // Telemetry for two minutes on the candidate, but the operator's commands never arrive.
    for k in 0..1200 {
        let t = 100.0 + f64::from(k) * 0.1;
        r.on_telemetry(t, Some(4), 0.8, Some(0.8), false);
        assert_eq!(r.poll(t), None);
    }
    assert_eq!(r.candidate(), Some(4));
}

#[test]
fn a_version_that_comes_before_the_canary_has_a_baseline_waits_for_one() {
    let mut r = Rollout::new(cfg(), Some(3));
    // 10 s of driving: 20 joined steps, fewer than the half of min_joined a baseline needs.
    drive(&mut r, 0.0, 10.0, Some(3), 4.0, 0.0);
    assert_eq!(r.on_version(4, 10.0), None, "no offer without a baseline");
    assert_eq!(r.candidate(), None);
    // Once the canary has driven long enough on the fleet's weights, the waiting version goes out.
    let acts = drive(&mut r, 10.0, 40.0, Some(3), 4.0, 0.0);
    let (t, a) = acts.first().expect("an offer once the baseline exists");
    assert_eq!(*a, Action::Offer { version: 4 });
    assert!((24.0..26.0).contains(t), "offered at {t}");
}

#[test]
fn a_canary_that_stops_driving_the_version_it_is_watched_on_rolls_it_back() {
    for (reported, why) in [(None, "benched"), (Some(3), "drives v3 instead")] {
        let mut r = Rollout::new(cfg(), Some(3));
        drive(&mut r, 0.0, 100.0, Some(3), 4.0, 30.0);
        r.on_version(4, 100.0);
        assert!(drive(&mut r, 100.0, 120.0, Some(4), 4.0, 30.0).is_empty());
        r.on_telemetry(120.0, reported, 0.8, Some(0.8), false);
        match r.poll(120.0) {
            Some(Action::RollBack { version: 4, reason }) => {
                assert!(reason.contains(why), "{reason}")
            }
            a => panic!("want a rollback ({why}), got {a:?}"),
        }
        assert!(r.rejected().contains(&4));
        assert_eq!(r.fleet_version(), Some(3));
    }
}
