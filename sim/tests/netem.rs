//! Delay-line behaviour: timing, ordering, loss, outages, parsing.

use ward_sim::netem::*;

fn line(spec: &str, seed: u64) -> DelayLine<u32> {
    let profile: DelayProfile = spec.parse().expect("valid spec");
    DelayLine::new(profile, seed).expect("valid profile")
}

#[test]
fn constant_30_releases_exactly_30_s_later() {
    let mut l = line("30", 1);
    for i in 0..100u32 {
        let t = f64::from(i) * 0.1;
        assert_eq!(
            l.push(t, i),
            Delivery::Scheduled {
                release_at_s: t + 30.0
            }
        );
    }
    let mut out = Vec::new();
    l.pop_due(29.99, &mut out);
    assert!(out.is_empty());
    l.pop_due(30.0, &mut out);
    assert_eq!(out, vec![0]);
    l.pop_due(1000.0, &mut out);
    assert_eq!(out, (0..100).collect::<Vec<_>>());
    let c = l.counters();
    assert_eq!(
        (c.sent, c.delivered, c.lost_random, c.lost_outage),
        (100, 100, 0, 0)
    );
    assert_eq!(l.pending(), 0);
}

#[test]
fn ramp_values() {
    let p: DelayProfile = "ramp:0:30:600".parse().expect("ramp");
    assert_eq!(
        p.base,
        DelayBase::Ramp {
            from_s: 0.0,
            to_s: 30.0,
            start_s: 0.0,
            duration_s: 600.0
        }
    );
    for (t, d) in [
        (-5.0, 0.0),
        (0.0, 0.0),
        (300.0, 15.0),
        (600.0, 30.0),
        (900.0, 30.0),
    ] {
        assert!((p.base.at(t) - d).abs() < 1e-12, "t {t}");
    }
    let mut l = DelayLine::<()>::new(p, 3).expect("line");
    assert_eq!(
        l.push(150.0, ()),
        Delivery::Scheduled {
            release_at_s: 157.5
        }
    );
    let late: DelayProfile = "ramp:10:20:100:50".parse().expect("ramp with start");
    assert_eq!(late.base.at(40.0), 10.0);
    assert_eq!(late.base.at(100.0), 15.0);
}

fn release_times(l: &mut DelayLine<u32>, n: u32) -> Vec<f64> {
    (0..n)
        .map(|i| match l.push(f64::from(i) * 0.05, i) {
            Delivery::Scheduled { release_at_s } => release_at_s,
            Delivery::Lost { .. } => panic!("no loss configured"),
        })
        .collect()
}

#[test]
fn fifo_with_jitter_when_reorder_is_off() {
    let mut l = line("5,jitter:1", 7);
    let r = release_times(&mut l, 2000);
    assert!(
        r.windows(2).all(|w| w[1] >= w[0]),
        "release times went backwards"
    );
    let mut out = Vec::new();
    l.pop_due(1e9, &mut out);
    assert_eq!(out, (0..2000).collect::<Vec<_>>());
}

#[test]
fn jitter_reorders_when_allowed() {
    let mut l = line("5,jitter:1,reorder", 7);
    let r = release_times(&mut l, 2000);
    assert!(r.windows(2).any(|w| w[1] < w[0]));
    let mut out = Vec::new();
    // Pop progressively: what comes out is always in release order.
    let mut popped_times = Vec::new();
    let mut now = 0.0;
    while l.pending() > 0 {
        now += 0.5;
        let before = out.len();
        l.pop_due(now, &mut out);
        for &id in &out[before..] {
            popped_times.push(r[id as usize]);
            assert!(r[id as usize] <= now);
        }
    }
    assert!(popped_times.windows(2).all(|w| w[1] >= w[0]));
    assert!(out.windows(2).any(|w| w[1] < w[0]), "nothing was reordered");
    assert_eq!(out.len(), 2000);
}

#[test]
fn ties_pop_in_push_order() {
    let mut l = line("1,reorder", 0);
    for i in 0..10 {
        l.push(0.0, i);
    }
    let mut out = Vec::new();
    l.pop_due(1.0, &mut out);
    assert_eq!(out, (0..10).collect::<Vec<_>>());
}

#[test]
fn loss_fraction_within_tolerance() {
    let mut l = line("0.1,loss:0.2", 11);
    let mut lost = 0;
    for i in 0..10_000u32 {
        if let Delivery::Lost { reason } = l.push(f64::from(i) * 0.01, i) {
            assert_eq!(reason, LossReason::Loss);
            lost += 1;
        }
    }
    // Binomial std dev is sqrt(10k·0.2·0.8) = 40: ±5σ.
    assert!((1800..=2200).contains(&lost), "lost {lost}");
    assert_eq!(l.counters().lost_random, lost);
    assert_eq!(l.pending() as u64, 10_000 - lost);
}

#[test]
fn outage_drops_messages_sent_while_link_is_down() {
    let mut l = line("2,outage:10:5,outage:30:1", 5);
    let mut outcomes = Vec::new();
    for i in 0..400u32 {
        let t = f64::from(i) * 0.1;
        outcomes.push((t, l.push(t, i)));
    }
    for (t, d) in &outcomes {
        let down = (10.0..15.0).contains(t) || (30.0..31.0).contains(t);
        assert_eq!(
            matches!(
                d,
                Delivery::Lost {
                    reason: LossReason::Outage
                }
            ),
            down,
            "t {t}"
        );
    }
    assert_eq!(l.counters().lost_outage, 60);
}

#[test]
fn spikes_add_extra_delay_in_windows() {
    let mut l = line("1,spikes:0.05:10:2", 9);
    let mut spiked = 0;
    for i in 0..20_000u32 {
        let t = f64::from(i) * 0.1;
        if let Delivery::Scheduled { release_at_s } = l.push(t, i) {
            let d = release_at_s - t;
            // FIFO may stretch the tail after a spike, but never below the base.
            assert!((1.0 - 1e-9..=11.0 + 1e-9).contains(&d), "delay {d}");
            if d > 10.5 {
                spiked += 1;
            }
        }
    }
    // Expected spike duty ≈ 1 − e^(−0.05·2) ≈ 9.5 % of messages.
    assert!((1000..=3000).contains(&spiked), "spiked {spiked}");
}

#[test]
fn delays_are_capped_at_60_s() {
    let mut l = line("59,jitter:5,reorder", 2);
    for i in 0..1000u32 {
        let t = f64::from(i);
        if let Delivery::Scheduled { release_at_s } = l.push(t, i) {
            assert!(release_at_s - t <= MAX_DELAY_S && release_at_s >= t);
        }
    }
}

#[test]
fn deterministic_for_a_seed() {
    let run = |seed| {
        let mut l = line("3,jitter:0.5,loss:0.1,spikes:0.1:4:1,reorder", seed);
        (0..500u32)
            .map(|i| l.push(f64::from(i) * 0.1, i))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4), run(5));
}

#[test]
fn non_finite_send_time_is_rejected() {
    let mut l = line("1", 0);
    assert_eq!(
        l.push(f64::NAN, 0),
        Delivery::Lost {
            reason: LossReason::InvalidTime
        }
    );
    assert_eq!(l.counters().rejected_invalid_time, 1);
    assert_eq!(l.pending(), 0);
}

#[test]
fn parse_round_trips() {
    for spec in [
        "30",
        "constant:0.25",
        "ramp:0:30:600",
        "ramp:5:30:600:120",
        "cycle:300:0:0.5:30:60,jitter:0.5,outage:600:120",
        "30,jitter:0.5,loss:0.2,spikes:0.01:5:2,outage:300:60,reorder",
        " 12 , outage:1:2 , outage:10:0.5 ",
    ] {
        let p: DelayProfile = spec.parse().unwrap_or_else(|e| panic!("{spec}: {e}"));
        let again: DelayProfile = p.to_string().parse().expect("canonical form parses");
        assert_eq!(p, again, "{spec} -> {p}");
    }
    let p: DelayProfile = "30,jitter:0.5,loss:0.2,spikes:0.01:5:2,outage:300:60,reorder"
        .parse()
        .expect("full");
    assert_eq!(p.jitter_s, 0.5);
    assert_eq!(p.loss, 0.2);
    assert_eq!(
        p.spikes,
        Some(Spikes {
            rate_per_s: 0.01,
            extra_s: 5.0,
            length_s: 2.0
        })
    );
    assert_eq!(
        p.outages,
        vec![Outage {
            start_s: 300.0,
            duration_s: 60.0
        }]
    );
    assert!(p.reorder);
}

#[test]
fn parse_rejects_garbage() {
    let err = |s: &str| s.parse::<DelayProfile>().expect_err(s);
    assert_eq!(err(""), NetemError::Empty);
    assert!(matches!(err("fast"), NetemError::UnknownItem(_)));
    assert!(matches!(err("30,wobble:3"), NetemError::UnknownItem(_)));
    assert!(matches!(err("constant:abc"), NetemError::BadNumber { .. }));
    assert!(matches!(err("constant:nan"), NetemError::BadNumber { .. }));
    assert!(matches!(err("ramp:0:30"), NetemError::Arity { .. }));
    assert!(matches!(err("30,spikes:1:2"), NetemError::Arity { .. }));
    assert!(matches!(err("30,reorder:1"), NetemError::Arity { .. }));
    assert!(matches!(err("-1"), NetemError::OutOfRange { .. }));
    assert!(matches!(err("61"), NetemError::OutOfRange { .. }));
    assert!(matches!(err("30,loss:1.5"), NetemError::OutOfRange { .. }));
    assert!(matches!(err("30,jitter:-1"), NetemError::OutOfRange { .. }));
    assert!(matches!(
        err("30,loss:0.1,loss:0.2"),
        NetemError::Duplicate("loss")
    ));
    assert!(matches!(err("30,"), NetemError::UnknownItem(_)));
    assert!(matches!(err("cycle:300"), NetemError::Arity { .. }));
    assert!(matches!(err("cycle:0:1:2"), NetemError::OutOfRange { .. }));
    assert!(matches!(
        err("cycle:60:1:90"),
        NetemError::OutOfRange { .. }
    ));
    assert!(matches!(err("cycle:60:1:x"), NetemError::BadNumber { .. }));
}

#[test]
fn a_cycle_holds_each_delay_in_turn_and_starts_over() {
    let p: DelayProfile = "cycle:100:0:5:30".parse().expect("cycle");
    assert_eq!(
        p.base,
        DelayBase::Cycle {
            every_s: 100.0,
            delays_s: vec![0.0, 5.0, 30.0]
        }
    );
    for (t, d) in [
        (-1.0, 0.0),
        (0.0, 0.0),
        (99.9, 0.0),
        (100.0, 5.0),
        (250.0, 30.0),
        (300.0, 0.0),
        (410.0, 5.0),
    ] {
        assert_eq!(p.base.at(t), d, "t {t}");
    }
    // FIFO across the step down: a message sent at 300 s (0 s delay) waits for
    // the one sent at 299.9 s (30 s delay), never overtaking it.
    let mut l = DelayLine::<()>::new(p, 1).expect("line");
    assert_eq!(
        l.push(299.9, ()),
        Delivery::Scheduled {
            release_at_s: 329.9
        }
    );
    assert_eq!(
        l.push(300.0, ()),
        Delivery::Scheduled {
            release_at_s: 329.9
        }
    );
}
