//! Who may do what, and who is driving: dashboard roles, the one-driver
//! control lease, and validation of the commands a dashboard user sends.
//! Pure logic, free of I/O, so tests drive it directly.

use serde::{Deserialize, Serialize};
use ward_proto::{Action, Goal, Mode};

/// Highest speed a dashboard user may command, m/s. Above the fastest zone
/// limit of the ward (1.0 m/s) so the robot's own zone limits stay the ones
/// that bite, and far below the wire limit (5 m/s).
pub const MAX_CMD_SPEED_MPS: f64 = 1.5;

/// Dashboard roles, from least to most trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Watches: state, map, plots, sensors. Cannot send anything to a robot.
    Viewer,
    /// Drives (when holding control) and may engage an E-stop at any time.
    Operator,
    /// An operator who also sees the patients' vitals (each read audited).
    Clinician,
    /// An operator who may also take control from another driver and release
    /// an E-stop without holding control.
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Operator => "operator",
            Role::Clinician => "clinician",
            Role::Admin => "admin",
        }
    }
}

impl std::str::FromStr for Role {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "viewer" => Ok(Role::Viewer),
            "operator" => Ok(Role::Operator),
            "clinician" => Ok(Role::Clinician),
            "admin" => Ok(Role::Admin),
            _ => Err(format!(
                "unknown role `{s}` (viewer, operator, clinician or admin)"
            )),
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a request is refused (mapped to HTTP statuses by the API).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// The role never allows this (403).
    #[error("role `{role}` may not {what}")]
    Forbidden { role: Role, what: &'static str },
    /// Allowed in principle, but someone else holds control (409).
    #[error("{holder} holds control of the robot; take control first")]
    HeldBy { holder: String },
    /// Allowed in principle, but nobody gave this user control (409).
    #[error("take control of the robot before driving it")]
    NotDriver,
    /// The command itself is out of range or malformed (400).
    #[error("{0}")]
    Invalid(String),
    /// The gateway cannot send yet, e.g. it has not learnt the Ward clock (503).
    #[error("{0}")]
    NotReady(String),
}

impl Refusal {
    /// Stable machine-readable code for the JSON error body.
    pub fn code(&self) -> &'static str {
        match self {
            Refusal::Forbidden { .. } => "forbidden",
            Refusal::HeldBy { .. } => "control_held",
            Refusal::NotDriver => "not_driver",
            Refusal::Invalid(_) => "invalid_command",
            Refusal::NotReady(_) => "not_ready",
        }
    }
}

/// The human holding control of the robot, if any.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Holder {
    pub user: String,
    /// Unix time control was taken, s.
    pub since_unix_s: f64,
    /// For a user at another station: when that station last renewed the
    /// lease, Unix s. Such a lease lapses [`REMOTE_LEASE_S`] after.
    #[serde(skip)]
    pub renewed_unix_s: Option<f64>,
}

/// A lease held from another operator station lapses this long after its
/// station's last renewal, s: a station that crashed or was cut off gives
/// the robot back to its own station (and, in simulation, its scripted
/// operator) instead of holding it for a driver who can no longer drive.
pub const REMOTE_LEASE_S: f64 = 10.0;
/// How often a station renews the leases its users hold elsewhere, s (three
/// renewals fit in one lease, so one lost message costs nothing).
pub const RENEW_EVERY_S: f64 = 3.0;

/// The control lease: at most one human driver per robot; while nobody holds
/// it, the scripted operator (simulation) or nobody (deployment) drives.
#[derive(Debug, Clone, Default)]
pub struct Control {
    holder: Option<Holder>,
}

impl Control {
    pub fn holder(&self) -> Option<&Holder> {
        self.holder.as_ref()
    }

    /// True while a human holds control: the scripted operator yields.
    pub fn human_driving(&self) -> bool {
        self.holder.is_some()
    }

    pub fn is_driver(&self, user: &str) -> bool {
        self.holder.as_ref().is_some_and(|h| h.user == user)
    }

    /// Takes control. An admin may `force` it away from another driver.
    pub fn take(
        &mut self,
        user: &str,
        role: Role,
        force: bool,
        now_unix_s: f64,
    ) -> Result<(), Refusal> {
        if role < Role::Operator {
            return Err(Refusal::Forbidden {
                role,
                what: "take control",
            });
        }
        match &self.holder {
            Some(h) if h.user == user => return Ok(()),
            Some(h) if !(force && role == Role::Admin) => {
                return Err(Refusal::HeldBy {
                    holder: h.user.clone(),
                })
            }
            _ => {}
        }
        self.holder = Some(Holder {
            user: user.to_string(),
            since_unix_s: now_unix_s,
            renewed_unix_s: None,
        });
        Ok(())
    }

    /// Takes control for a user at another station (as [`Control::take`]);
    /// the lease then lapses unless that station renews it.
    pub fn take_remote(
        &mut self,
        user: &str,
        role: Role,
        force: bool,
        now_unix_s: f64,
    ) -> Result<(), Refusal> {
        self.take(user, role, force, now_unix_s)?;
        self.renew(user, now_unix_s)
    }

    /// Keeps a remote holder's lease: refused if `user` no longer holds it.
    pub fn renew(&mut self, user: &str, now_unix_s: f64) -> Result<(), Refusal> {
        match self.holder.as_mut() {
            Some(h) if h.user == user => {
                h.renewed_unix_s = Some(now_unix_s);
                Ok(())
            }
            Some(h) => Err(Refusal::HeldBy {
                holder: h.user.clone(),
            }),
            None => Err(Refusal::NotDriver),
        }
    }

    /// Drops a remote holder whose station has not renewed for
    /// [`REMOTE_LEASE_S`]; returns who lost the lease.
    pub fn lapse(&mut self, now_unix_s: f64) -> Option<String> {
        let h = self.holder.as_ref()?;
        let renewed = h.renewed_unix_s?;
        if now_unix_s - renewed <= REMOTE_LEASE_S {
            return None;
        }
        self.holder.take().map(|h| h.user)
    }

    /// Gives control back. The holder may, and an admin may release anyone.
    pub fn release(&mut self, user: &str, role: Role) -> Result<(), Refusal> {
        match &self.holder {
            None => Ok(()),
            Some(h) if h.user == user || role == Role::Admin => {
                self.holder = None;
                Ok(())
            }
            Some(h) => Err(Refusal::HeldBy {
                holder: h.user.clone(),
            }),
        }
    }

    /// Drops control if `user` holds it (logout, session expiry, user removed).
    pub fn drop_user(&mut self, user: &str) -> bool {
        if self.is_driver(user) {
            self.holder = None;
            true
        } else {
            false
        }
    }

    /// May `user` send a driving command now?
    pub fn check_drive(&self, user: &str, role: Role) -> Result<(), Refusal> {
        if role < Role::Operator {
            return Err(Refusal::Forbidden {
                role,
                what: "drive",
            });
        }
        match &self.holder {
            Some(h) if h.user == user => Ok(()),
            Some(h) => Err(Refusal::HeldBy {
                holder: h.user.clone(),
            }),
            None => Err(Refusal::NotDriver),
        }
    }

    /// May `user` engage (any operator, driver or not: safety first) or
    /// release (the driver or an admin) the E-stop?
    pub fn check_estop(&self, user: &str, role: Role, engage: bool) -> Result<(), Refusal> {
        if role < Role::Operator {
            return Err(Refusal::Forbidden {
                role,
                what: "use the E-stop",
            });
        }
        if engage || role == Role::Admin {
            return Ok(());
        }
        match &self.holder {
            Some(h) if h.user == user => Ok(()),
            Some(h) => Err(Refusal::HeldBy {
                holder: h.user.clone(),
            }),
            None => Err(Refusal::NotDriver),
        }
    }
}

/// May this role read the audit trail? Operators see it too: it is the
/// record of what was sent to the robot they may drive.
pub fn may_read_audit(role: Role) -> bool {
    role >= Role::Operator
}

/// May this role see patients' vitals? Clinicians and admins only; every
/// read is audited.
pub fn sees_vitals(role: Role) -> bool {
    role >= Role::Clinician
}

/// A speed setpoint request → the wire action.
pub fn speed_action(v_mps: f64) -> Result<Action, Refusal> {
    if !v_mps.is_finite() {
        return Err(Refusal::Invalid("v_mps must be a finite number".into()));
    }
    if !(0.0..=MAX_CMD_SPEED_MPS).contains(&v_mps) {
        return Err(Refusal::Invalid(format!(
            "v_mps {v_mps} is outside 0 … {MAX_CMD_SPEED_MPS} m/s (the robot does not reverse on command)"
        )));
    }
    Ok(Action::Speed { v_mps })
}

pub fn mode_action(mode: &str) -> Result<Action, Refusal> {
    let mode = match mode {
        "manual" => Mode::Manual,
        "assisted" => Mode::Assisted,
        "autonomous" => Mode::Autonomous,
        other => {
            return Err(Refusal::Invalid(format!(
                "unknown mode `{other}` (manual, assisted or autonomous)"
            )))
        }
    };
    Ok(Action::SetMode { mode })
}

pub fn goal_action(goal: &str) -> Result<Action, Refusal> {
    let goal = match goal {
        "a" | "A" => Goal::A,
        "b" | "B" => Goal::B,
        other => return Err(Refusal::Invalid(format!("unknown goal `{other}` (a or b)"))),
    };
    Ok(Action::SetGoal { goal })
}

/// Which robots an E-stop is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EStopScope {
    /// The robot this gateway drives.
    Own,
    /// One robot of the fleet, by id.
    Robot(ward_proto::Id),
    /// This gateway's robot and every robot in its fleet view.
    All,
}

/// The `robot` of an E-stop request: none (this gateway's robot), a robot
/// id, or `all`.
pub fn estop_scope(robot: Option<&str>) -> Result<EStopScope, Refusal> {
    match robot {
        None => Ok(EStopScope::Own),
        Some("all") => Ok(EStopScope::All),
        Some(r) => ward_proto::Id::new(r)
            .map(EStopScope::Robot)
            .map_err(|e| Refusal::Invalid(format!("robot {r:?}: {e}"))),
    }
}

/// Free text the operator attaches to an E-stop; bounded like every wire text.
pub fn estop_reason(reason: Option<&str>) -> Result<String, Refusal> {
    let r = reason.unwrap_or("").trim();
    if r.len() > ward_proto::MAX_TEXT {
        return Err(Refusal::Invalid(format!(
            "reason is {} bytes, at most {} allowed",
            r.len(),
            ward_proto::MAX_TEXT
        )));
    }
    if r.chars().any(|c| c.is_control()) {
        return Err(Refusal::Invalid(
            "reason contains control characters".into(),
        ));
    }
    Ok(r.to_string())
}

/// A short human label of an action, as the audit trail and page show it.
pub fn action_label(a: &Action) -> String {
    match a {
        Action::Speed { v_mps } => format!("speed {v_mps:.2} m/s"),
        Action::Stop => "stop".into(),
        Action::SetMode { mode } => format!("mode {}", mode_str(*mode)),
        Action::SetGoal { goal } => format!("goal {}", goal_str(*goal)),
    }
}

pub fn mode_str(m: Mode) -> &'static str {
    match m {
        Mode::Manual => "manual",
        Mode::Assisted => "assisted",
        Mode::Autonomous => "autonomous",
    }
}

pub fn goal_str(g: Goal) -> &'static str {
    match g {
        Goal::A => "a",
        Goal::B => "b",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_driver_and_roles() {
        let mut c = Control::default();
        assert!(matches!(
            c.take("v", Role::Viewer, false, 0.0),
            Err(Refusal::Forbidden { .. })
        ));
        assert_eq!(c.check_drive("o1", Role::Operator), Err(Refusal::NotDriver));
        c.take("o1", Role::Operator, false, 1.0).expect("free");
        assert!(c.human_driving());
        assert_eq!(c.check_drive("o1", Role::Operator), Ok(()));
        assert_eq!(
            c.take("o2", Role::Operator, true, 2.0),
            Err(Refusal::HeldBy {
                holder: "o1".into()
            }),
            "only an admin may force"
        );
        assert_eq!(
            c.check_drive("o2", Role::Operator),
            Err(Refusal::HeldBy {
                holder: "o1".into()
            })
        );
        assert!(matches!(
            c.check_drive("o1", Role::Viewer),
            Err(Refusal::Forbidden { .. })
        ));
        assert_eq!(
            c.release("o2", Role::Operator),
            Err(Refusal::HeldBy {
                holder: "o1".into()
            })
        );
        c.take("adm", Role::Admin, true, 3.0).expect("admin forces");
        assert!(c.is_driver("adm"));
        assert!(!c.drop_user("o1"));
        assert!(c.drop_user("adm"));
        assert!(!c.human_driving());
    }

    #[test]
    fn estop_rules() {
        let mut c = Control::default();
        assert!(c.check_estop("v", Role::Viewer, true).is_err());
        assert_eq!(
            c.check_estop("o1", Role::Operator, true),
            Ok(()),
            "anyone operating may stop"
        );
        assert_eq!(
            c.check_estop("o1", Role::Operator, false),
            Err(Refusal::NotDriver)
        );
        c.take("o1", Role::Operator, false, 0.0).expect("free");
        assert_eq!(c.check_estop("o1", Role::Operator, false), Ok(()));
        assert!(c.check_estop("o2", Role::Operator, false).is_err());
        assert_eq!(c.check_estop("adm", Role::Admin, false), Ok(()));
    }

    #[test]
    fn command_validation() {
        assert_eq!(speed_action(0.5), Ok(Action::Speed { v_mps: 0.5 }));
        assert!(speed_action(-0.1).is_err());
        assert!(speed_action(MAX_CMD_SPEED_MPS + 0.01).is_err());
        assert!(speed_action(f64::NAN).is_err());
        assert!(speed_action(f64::INFINITY).is_err());
        assert_eq!(
            mode_action("manual"),
            Ok(Action::SetMode { mode: Mode::Manual })
        );
        assert!(mode_action("turbo").is_err());
        assert_eq!(goal_action("a"), Ok(Action::SetGoal { goal: Goal::A }));
        assert!(goal_action("c").is_err());
        assert!(estop_reason(Some(&"x".repeat(129))).is_err());
        assert!(estop_reason(Some("a\u{7}")).is_err());
        assert_eq!(estop_reason(None), Ok(String::new()));
        assert_eq!(Refusal::NotDriver.code(), "not_driver");
        assert_eq!("admin".parse::<Role>(), Ok(Role::Admin));
        assert!("root".parse::<Role>().is_err());
    }

    #[test]
    fn a_lease_held_from_another_station_lapses_unless_renewed_and_a_local_one_never() {
        let mut c = Control::default();
        c.take_remote("op@r1", Role::Operator, false, 100.0)
            .expect("free");
        assert_eq!(
            c.take("doc", Role::Clinician, false, 101.0),
            Err(Refusal::HeldBy {
                holder: "op@r1".into()
            }),
            "the remote holder holds the one lease"
        );
        assert_eq!(c.lapse(100.0 + REMOTE_LEASE_S), None);
        c.renew("op@r1", 108.0).expect("holder renews");
        assert_eq!(c.lapse(108.0 + REMOTE_LEASE_S), None);
        assert_eq!(c.lapse(108.1 + REMOTE_LEASE_S), Some("op@r1".into()));
        assert!(!c.human_driving());
        assert_eq!(c.renew("op@r1", 120.0), Err(Refusal::NotDriver));
        c.take("doc", Role::Clinician, false, 121.0)
            .expect("free again");
        assert_eq!(
            c.renew("op@r1", 122.0),
            Err(Refusal::HeldBy {
                holder: "doc".into()
            })
        );
        assert_eq!(c.lapse(1e9), None, "a local driver's lease never lapses");
    }
}
