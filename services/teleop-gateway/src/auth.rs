//! Sessions and login throttling, as pure logic over explicit instants (the
//! HTTP layer owns the cookies and the clock). A session is a random 256-bit
//! token held in memory; it dies on logout, after [`IDLE`] without a request,
//! after [`LIFETIME`] whatever happens, or when its user's role changes or the
//! user is removed from the users file.

use std::collections::{HashMap, VecDeque};
use std::net::IpAddr;
use std::time::{Duration, Instant};

use crate::control::Role;

/// Name of the session cookie.
pub const COOKIE: &str = "ward_session";
/// A session without any request for this long ends.
pub const IDLE: Duration = Duration::from_secs(2 * 3600);
/// No session lives longer than a (long) shift.
pub const LIFETIME: Duration = Duration::from_secs(12 * 3600);

/// Login attempts allowed per client address per [`WINDOW`].
pub const MAX_ATTEMPTS_PER_IP: usize = 30;
/// Failed logins allowed per username per [`WINDOW`].
pub const MAX_FAILURES_PER_USER: usize = 5;
pub const WINDOW: Duration = Duration::from_secs(60);

#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    pub user: String,
    pub role: Role,
    pub created: Instant,
    pub last_seen: Instant,
}

#[derive(Debug, Default)]
pub struct Sessions {
    by_token: HashMap<String, Session>,
}

/// A fresh 256-bit token, hex.
pub fn new_token() -> String {
    use rand::RngCore;
    let mut b = [0u8; 32];
    rand::rng().fill_bytes(&mut b);
    b.iter().map(|x| format!("{x:02x}")).collect()
}

impl Sessions {
    pub fn create(&mut self, user: &str, role: Role, now: Instant) -> String {
        let token = new_token();
        self.by_token.insert(
            token.clone(),
            Session {
                user: user.to_string(),
                role,
                created: now,
                last_seen: now,
            },
        );
        token
    }

    /// The live session for `token`, touched; `None` if unknown or expired
    /// (an expired one is removed).
    pub fn touch(&mut self, token: &str, now: Instant) -> Option<Session> {
        let s = self.by_token.get_mut(token)?;
        let alive =
            now.duration_since(s.last_seen) < IDLE && now.duration_since(s.created) < LIFETIME;
        if !alive {
            self.by_token.remove(token);
            return None;
        }
        s.last_seen = now;
        Some(s.clone())
    }

    pub fn remove(&mut self, token: &str) -> Option<Session> {
        self.by_token.remove(token)
    }

    /// Ends sessions whose user no longer exists or has another role now;
    /// returns the users affected.
    pub fn revoke_changed(&mut self, current: impl Fn(&str) -> Option<Role>) -> Vec<String> {
        let mut gone = Vec::new();
        self.by_token.retain(|_, s| {
            let keep = current(&s.user) == Some(s.role);
            if !keep {
                gone.push(s.user.clone());
            }
            keep
        });
        gone
    }

    /// Drops expired sessions; returns their users (e.g. to release control).
    pub fn sweep(&mut self, now: Instant) -> Vec<String> {
        let mut gone = Vec::new();
        self.by_token.retain(|_, s| {
            let keep =
                now.duration_since(s.last_seen) < IDLE && now.duration_since(s.created) < LIFETIME;
            if !keep {
                gone.push(s.user.clone());
            }
            keep
        });
        gone
    }

    pub fn user_has_session(&self, user: &str) -> bool {
        self.by_token.values().any(|s| s.user == user)
    }

    pub fn len(&self) -> usize {
        self.by_token.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_token.is_empty()
    }
}

/// Sliding-window login throttle: per client address (all attempts) and per
/// username (failures), so neither one address nor many can guess a password.
#[derive(Debug, Default)]
pub struct LoginLimiter {
    by_ip: HashMap<IpAddr, VecDeque<Instant>>,
    failures: HashMap<String, VecDeque<Instant>>,
}

fn prune(q: &mut VecDeque<Instant>, now: Instant) {
    while q.front().is_some_and(|t| now.duration_since(*t) >= WINDOW) {
        q.pop_front();
    }
}

fn retry_after(q: &VecDeque<Instant>, now: Instant) -> Duration {
    q.front()
        .map_or(WINDOW, |t| WINDOW.saturating_sub(now.duration_since(*t)))
        .max(Duration::from_secs(1))
}

impl LoginLimiter {
    /// Counts an attempt; `Err(retry_after)` when over a limit (the attempt
    /// is then not even checked against the password).
    pub fn attempt(&mut self, ip: IpAddr, user: &str, now: Instant) -> Result<(), Duration> {
        let q = self.by_ip.entry(ip).or_default();
        prune(q, now);
        if q.len() >= MAX_ATTEMPTS_PER_IP {
            return Err(retry_after(q, now));
        }
        if let Some(f) = self.failures.get_mut(user) {
            prune(f, now);
            if f.len() >= MAX_FAILURES_PER_USER {
                return Err(retry_after(f, now));
            }
        }
        q.push_back(now);
        Ok(())
    }

    pub fn failed(&mut self, user: &str, now: Instant) {
        // Bounded memory: usernames guessed at random must not grow the map forever.
        if self.failures.len() > 10_000 {
            self.failures.retain(|_, q| {
                prune(q, now);
                !q.is_empty()
            });
        }
        self.failures
            .entry(user.to_string())
            .or_default()
            .push_back(now);
    }

    pub fn succeeded(&mut self, user: &str) {
        self.failures.remove(user);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sessions_expire_and_revoke() {
        let t0 = Instant::now();
        let mut s = Sessions::default();
        let tok = s.create("ann", Role::Operator, t0);
        assert_eq!(tok.len(), 64);
        assert_ne!(
            tok,
            s.create("ann", Role::Operator, t0),
            "tokens are random"
        );
        assert!(s.touch(&tok, t0 + Duration::from_secs(60)).is_some());
        assert!(s.touch("nope", t0).is_none());
        // Idle too long.
        assert!(s.touch(&tok, t0 + Duration::from_secs(60) + IDLE).is_none());
        assert!(
            s.touch(&tok, t0 + Duration::from_secs(61)).is_none(),
            "removed"
        );
        // Lifetime, however busy.
        let tok = s.create("bob", Role::Viewer, t0);
        let mut t = t0;
        while t < t0 + LIFETIME - Duration::from_secs(3600) {
            t += Duration::from_secs(3600);
            assert!(s.touch(&tok, t).is_some());
        }
        assert!(s.touch(&tok, t0 + LIFETIME).is_none());
        // Role change ends the session.
        let tok = s.create("cat", Role::Admin, t0);
        let gone = s.revoke_changed(|u| {
            if u == "cat" {
                Some(Role::Viewer)
            } else {
                Some(Role::Operator)
            }
        });
        assert!(gone.contains(&"cat".to_string()));
        assert!(s.touch(&tok, t0).is_none());
    }

    #[test]
    fn limiter_throttles_ip_and_user() {
        let t0 = Instant::now();
        let ip: IpAddr = "127.0.0.1".parse().expect("ip");
        let ip2: IpAddr = "127.0.0.2".parse().expect("ip");
        let mut l = LoginLimiter::default();
        for _ in 0..MAX_FAILURES_PER_USER {
            assert!(l.attempt(ip, "ann", t0).is_ok());
            l.failed("ann", t0);
        }
        let wait = l
            .attempt(ip2, "ann", t0)
            .expect_err("user locked from any address");
        assert!(wait <= WINDOW && wait >= Duration::from_secs(1));
        assert!(l.attempt(ip2, "bob", t0).is_ok(), "other users unaffected");
        assert!(l.attempt(ip2, "ann", t0 + WINDOW).is_ok(), "window slides");
        let mut l = LoginLimiter::default();
        for i in 0..MAX_ATTEMPTS_PER_IP {
            assert!(l.attempt(ip, &format!("u{i}"), t0).is_ok());
        }
        assert!(l.attempt(ip, "zed", t0).is_err(), "address throttled");
        assert!(l.attempt(ip2, "zed", t0).is_ok());
        l.succeeded("zed");
    }
}
