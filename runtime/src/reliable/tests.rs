//! A sender and a receiver over lossy, repeating and restarting links.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::*;
use crate::{Outbox, TaskId};

const KEY: &str = "ward/gh1/robot/r1/experience";

fn limits() -> SenderLimits {
    SenderLimits {
        resend_after_s: 6.0,
        max_pending: 3,
    }
}

/// Messages are their number as text, so renumbering is visible.
fn sender(spool: Option<PathBuf>) -> Sender {
    Sender::new(
        limits(),
        spool,
        Box::new(|seq, _| Some(seq.to_string().into_bytes())),
    )
}

fn outbox() -> Outbox {
    Outbox::new(&TaskId::new("robot-agent", "r1").expect("id"))
}

fn sent(out: &mut Outbox) -> Vec<String> {
    out.drain()
        .map(|o| String::from_utf8(o.payload).expect("text"))
        .collect()
}

fn send(s: &mut Sender, t_s: f64, out: &mut Outbox) {
    s.send(KEY, t_s, out, |seq| seq.to_string().into_bytes());
}

/// A sender and a receiver over a bus that loses what `lose` says: every
/// message ends at the receiver exactly once and in order. (The first one
/// arrives: a stream starts at the first number its receiver hears.)
#[test]
fn a_lossy_bus_delivers_each_message_once_in_order() {
    let mut s = Sender::new(
        SenderLimits {
            resend_after_s: 6.0,
            max_pending: 100,
        },
        None,
        Box::new(|seq, _| Some(seq.to_string().into_bytes())),
    );
    let mut r = Receiver::default();
    let mut out = outbox();
    let mut taken = Vec::new();
    // A third of all messages lost, at random (xorshift).
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut lose = |t: u64| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        t > 0 && rng % 3 == 0
    };
    for t in 0..200u64 {
        if t < 40 {
            send(&mut s, t as f64, &mut out);
        }
        s.resend_due(KEY, t as f64, &mut out);
        for m in out.drain() {
            if lose(t) {
                continue;
            }
            let seq: u64 = String::from_utf8(m.payload)
                .expect("text")
                .parse()
                .expect("n");
            if r.arrive("a", seq) == Arrival::Next {
                taken.push(seq);
            }
            if t % 5 == 0 {
                r.persisted();
            }
            s.on_ack(r.ack("a"));
        }
    }
    assert_eq!(taken, (0..40).collect::<Vec<_>>());
    assert!(s.resent.get() > 0, "losses were made good by resending");
    assert!(r.missing.get() > 0 && r.duplicates.get() + r.out_of_order.get() > 0);
}

#[test]
fn keeps_until_durable_and_resends_what_the_receiver_lacks() {
    let mut s = sender(None);
    let mut out = outbox();
    for t in 0..3 {
        send(&mut s, t as f64, &mut out);
    }
    assert_eq!(sent(&mut out), ["0", "1", "2"]);
    s.on_ack(Ack {
        durable_next_seq: 1,
        received_next_seq: 2,
    });
    assert_eq!(s.pending(), 2);
    assert_eq!(
        s.resend_due(KEY, 4.0, &mut out),
        0,
        "not before resend_after_s"
    );
    assert_eq!(s.resend_due(KEY, 10.5, &mut out), 1);
    assert_eq!(sent(&mut out), ["2"], "from received_next_seq, same number");
    // A fourth and a fifth: the oldest waiting one is dropped and counted.
    send(&mut s, 11.0, &mut out);
    send(&mut s, 12.0, &mut out);
    assert_eq!((s.pending(), s.dropped.get()), (3, 1));
}

#[test]
fn continues_after_the_receivers_numbering() {
    let mut s = sender(None);
    let mut out = outbox();
    send(&mut s, 0.0, &mut out);
    let _ = sent(&mut out);
    s.on_ack(Ack {
        durable_next_seq: 7,
        received_next_seq: 7,
    });
    assert_eq!(s.next_seq(), 8);
    s.resend_due(KEY, 1.0, &mut out);
    s.resend_due(KEY, 8.0, &mut out);
    assert_eq!(sent(&mut out), ["7"], "the waiting message renumbered");
}

#[test]
fn the_spool_survives_a_restart() {
    let dir = std::env::temp_dir().join(format!("ward-reliable-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut out = outbox();
    {
        let mut s = sender(Some(dir.clone()));
        for t in 0..3 {
            send(&mut s, t as f64, &mut out);
        }
        s.on_ack(Ack {
            durable_next_seq: 1,
            received_next_seq: 1,
        });
    }
    let _ = sent(&mut out);
    let mut s = sender(Some(dir.clone()));
    assert_eq!((s.pending(), s.next_seq()), (2, 3));
    s.on_ack(Ack {
        durable_next_seq: 1,
        received_next_seq: 1,
    });
    s.resend_due(KEY, 0.0, &mut out);
    s.resend_due(KEY, 7.0, &mut out);
    assert_eq!(sent(&mut out), ["1", "2"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_receiver_takes_in_order_counts_gaps_once_and_acks_what_is_durable() {
    let mut r = Receiver::resume(BTreeMap::from([("a".to_string(), 5)]), true);
    assert_eq!(r.arrive("a", 4), Arrival::Duplicate);
    assert_eq!(r.arrive("a", 5), Arrival::Next);
    assert_eq!(
        r.arrive("a", 8),
        Arrival::Ahead {
            expected: 6,
            first: true
        }
    );
    assert_eq!(
        r.arrive("a", 9),
        Arrival::Ahead {
            expected: 6,
            first: false
        }
    );
    assert_eq!(
        r.arrive("b", 3),
        Arrival::Next,
        "a new stream starts where it is"
    );
    assert_eq!((r.missing.get(), r.out_of_order.get()), (2, 2));
    assert_eq!(
        r.ack("a"),
        Ack {
            durable_next_seq: 5,
            received_next_seq: 6
        }
    );
    r.persisted();
    assert_eq!(r.ack("a").durable_next_seq, 6);
    assert_eq!(r.ack("b").durable_next_seq, 4);
}
