//! The home station's side, driven message by message: a scripted robot's
//! operator yields while another station holds the lease.

use super::*;
use crate::task::TeleopConfig;
use ward_proto::{decode, encode, Keys, OperatorCommand};
use ward_runtime::Task;

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

/// r2's gateway in simulation, scripted, without a dashboard.
fn r2() -> TeleopGateway {
    TeleopGateway::new(TeleopConfig {
        site: id("gh1"),
        instance: id("r2"),
        robot: id("r2"),
        via_netem: false,
        simulated_clock: false,
        scripted: true,
        operator_key: None,
    })
    .expect("gateway")
}

fn intent(g: &mut TeleopGateway, t_s: f64, out: &mut Outbox) {
    let key = Keys::new(id("gh1")).sim_operator(&id("r2"));
    let c = OperatorCommand {
        robot: id("r2"),
        operator: "script".into(),
        issued_at_s: t_s,
        action: Action::Speed { v_mps: 0.5 },
        seal: None,
    };
    g.on_message(&key, &encode("sim/main", t_s as u64, t_s, &c), out);
}

fn ask(g: &mut TeleopGateway, n: u64, op: StationOp, out: &mut Outbox) {
    let key = Keys::new(id("gh1")).station_request(&id("r2"));
    let req = StationRequest {
        id: n,
        station: id("r1"),
        robot: id("r2"),
        user: "op".into(),
        role: "operator".into(),
        op,
    };
    g.on_message(&key, &encode("teleop-gateway/r1", n, 0.0, &req), out);
}

/// What left the gateway: commands to r2 (by whom) and answers to r1.
fn drained(out: &mut Outbox) -> Vec<String> {
    out.drain()
        .map(|o| {
            if let Ok(c) = decode::<OperatorCommand>(&o.key, &o.payload) {
                format!("cmd by {}", c.body.operator)
            } else if let Ok(r) = decode::<StationReply>(&o.key, &o.payload) {
                match r.body.outcome {
                    StationOutcome::Done { holder, .. } => format!("done, {holder:?}"),
                    StationOutcome::Refused { code, .. } => format!("refused {code}"),
                }
            } else {
                o.key
            }
        })
        .collect()
}

#[test]
fn the_scripted_operator_yields_while_another_station_holds_the_lease() {
    let mut g = r2();
    let mut out = Outbox::new(g.id());
    intent(&mut g, 1.0, &mut out);
    assert_eq!(drained(&mut out), ["cmd by script"]);
    ask(&mut g, 1, StationOp::Take { force: false }, &mut out);
    assert_eq!(drained(&mut out), ["done, Some(\"op@r1\")"]);
    intent(&mut g, 1.1, &mut out);
    assert!(drained(&mut out).is_empty(), "the script is muted");
    let speed = Action::Speed { v_mps: 0.3 };
    ask(&mut g, 2, StationOp::Command { action: speed }, &mut out);
    assert_eq!(drained(&mut out), ["cmd by op@r1", "done, Some(\"op@r1\")"]);
    let fast = Action::Speed { v_mps: 4.0 };
    ask(&mut g, 3, StationOp::Command { action: fast }, &mut out);
    assert_eq!(
        drained(&mut out),
        ["refused invalid_command"],
        "the dashboard's speed bound holds here too"
    );
    ask(
        &mut g,
        4,
        StationOp::EStopRelease {
            reason: String::new(),
        },
        &mut out,
    );
    assert_eq!(
        drained(&mut out),
        ["refused not_ready"],
        "no operator key here: nothing to seal a release with"
    );
    ask(&mut g, 5, StationOp::Release, &mut out);
    assert_eq!(drained(&mut out), ["done, None"]);
    intent(&mut g, 1.2, &mut out);
    assert_eq!(
        drained(&mut out),
        ["cmd by script"],
        "the script drives again"
    );
    ask(&mut g, 6, StationOp::Renew, &mut out);
    assert_eq!(drained(&mut out), ["refused not_driver"]);
}
