//! Sessions and login throttling, as pure logic over explicit instants (the
//! HTTP layer owns the cookies and the clock). A session is a random 256-bit
//! token held in memory; it dies on logout, after [`IDLE`] without a request,
//! after [`LIFETIME`] whatever happens, or when its user's role or password
//! changes or the user is removed from the users file.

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

/// Login attempts free per client address per [`WINDOW`]; beyond, that
/// address waits until the window moves on.
pub const FREE_PER_IP: usize = 30;
/// Failures a (client address, username) pair makes before it must wait.
pub const FREE_PAIR_FAILURES: u32 = 3;
/// The longest a (client address, username) pair waits after failures (the
/// wait doubles from 1 s with each failure beyond the free ones).
pub const MAX_PAIR_DELAY: Duration = Duration::from_secs(300);
/// Across all addresses, each failure for a username in the last [`WINDOW`]
/// slows that username's next password check by this much, up to
/// [`MAX_USER_DELAY`]: distributed guessing is slowed, and the user is never kept out.
pub const USER_DELAY_STEP: Duration = Duration::from_millis(200);
pub const MAX_USER_DELAY: Duration = Duration::from_secs(2);
pub const WINDOW: Duration = Duration::from_secs(60);
/// Most addresses, pairs and usernames tracked (they come from requests).
pub const MAX_TRACKED: usize = 10_000;

#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    pub user: String,
    pub role: Role,
    /// The user's password hash at login: a password change ends the session.
    pub credential: String,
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
    pub fn create(&mut self, user: &str, role: Role, credential: &str, now: Instant) -> String {
        let token = new_token();
        self.by_token.insert(
            token.clone(),
            Session {
                user: user.to_string(),
                role,
                credential: credential.to_string(),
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

    /// Ends sessions whose user no longer exists, has another role or another
    /// password now (`current`: role and password hash); returns the users affected.
    pub fn revoke_changed(
        &mut self,
        current: impl Fn(&str) -> Option<(Role, String)>,
    ) -> Vec<String> {
        let mut gone = Vec::new();
        self.by_token.retain(|_, s| {
            let keep = current(&s.user).is_some_and(|(r, c)| r == s.role && c == s.credential);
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

/// What the limiter says of a login attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// Check the password after waiting this long.
    Check { wait: Duration },
    /// This address (or this address for this username) must wait: not checked.
    Throttled { retry_after: Duration },
}

/// Login throttling by growing delay, never a lock-out. A guesser pays where
/// it guesses from: per client address (beyond [`FREE_PER_IP`] attempts a
/// window) and per (address, username) pair (a doubling wait after
/// [`FREE_PAIR_FAILURES`] failures). The user, from any other address, can
/// always log in; failures for a username from everywhere only slow its
/// password check, by at most [`MAX_USER_DELAY`].
#[derive(Debug, Default)]
pub struct LoginLimiter {
    by_ip: HashMap<IpAddr, VecDeque<Instant>>,
    /// Per (address, username): consecutive failures and the last one.
    pairs: HashMap<(IpAddr, String), (u32, Instant)>,
    /// Per username: failures in the last window, from any address.
    failures: HashMap<String, VecDeque<Instant>>,
    /// Attempts turned away (counted, not written one row each).
    pub throttled: u64,
}

fn prune(q: &mut VecDeque<Instant>, now: Instant) {
    while q.front().is_some_and(|t| now.duration_since(*t) >= WINDOW) {
        q.pop_front();
    }
}

fn pair_delay(failures: u32) -> Duration {
    match failures.checked_sub(FREE_PAIR_FAILURES) {
        None => Duration::ZERO,
        Some(n) => Duration::from_secs(1u64 << n.min(20)).min(MAX_PAIR_DELAY),
    }
}

impl LoginLimiter {
    /// Counts an attempt and says whether (and after what wait) to check it.
    pub fn attempt(&mut self, ip: IpAddr, user: &str, now: Instant) -> Gate {
        self.bound(now);
        let q = self.by_ip.entry(ip).or_default();
        prune(q, now);
        if q.len() >= FREE_PER_IP {
            self.throttled += 1;
            let retry_after = q
                .front()
                .map_or(WINDOW, |t| WINDOW.saturating_sub(now.duration_since(*t)));
            return Gate::Throttled {
                retry_after: retry_after.max(Duration::from_secs(1)),
            };
        }
        if let Some((n, last)) = self.pairs.get(&(ip, user.to_string())) {
            let until = *last + pair_delay(*n);
            if now < until {
                self.throttled += 1;
                return Gate::Throttled {
                    retry_after: (until - now).max(Duration::from_secs(1)),
                };
            }
        }
        q.push_back(now);
        let recent = self.failures.get_mut(user).map_or(0, |f| {
            prune(f, now);
            f.len() as u32
        });
        Gate::Check {
            wait: (USER_DELAY_STEP * recent).min(MAX_USER_DELAY),
        }
    }

    pub fn failed(&mut self, ip: IpAddr, user: &str, now: Instant) {
        self.bound(now);
        let p = self.pairs.entry((ip, user.to_string())).or_insert((0, now));
        *p = (p.0 + 1, now);
        self.failures
            .entry(user.to_string())
            .or_default()
            .push_back(now);
    }

    pub fn succeeded(&mut self, ip: IpAddr, user: &str) {
        self.pairs.remove(&(ip, user.to_string()));
    }

    /// Keeps every map within [`MAX_TRACKED`]: what the window has left behind
    /// goes first, then (a flood of new names) the oldest half.
    fn bound(&mut self, now: Instant) {
        if self.by_ip.len() > MAX_TRACKED {
            self.by_ip.retain(|_, q| {
                prune(q, now);
                !q.is_empty()
            });
        }
        if self.failures.len() > MAX_TRACKED {
            self.failures.retain(|_, q| {
                prune(q, now);
                !q.is_empty()
            });
        }
        if self.pairs.len() > MAX_TRACKED {
            self.pairs
                .retain(|_, (n, last)| now < *last + pair_delay(*n) + WINDOW);
        }
        for over in [self.by_ip.len(), self.failures.len(), self.pairs.len()] {
            if over > MAX_TRACKED {
                tracing::warn!(
                    tracked = over,
                    "login limiter over its bound after pruning: dropping the oldest half"
                );
            }
        }
        if self.pairs.len() > MAX_TRACKED {
            let mut by_age: Vec<_> = self.pairs.iter().map(|(k, p)| (p.1, k.clone())).collect();
            by_age.sort_by_key(|e| e.0);
            let excess = self.pairs.len() - MAX_TRACKED / 2;
            for (_, k) in by_age.into_iter().take(excess) {
                self.pairs.remove(&k);
            }
        }
        if self.by_ip.len() > MAX_TRACKED {
            self.by_ip.clear();
        }
        if self.failures.len() > MAX_TRACKED {
            self.failures.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sessions_expire_and_revoke() {
        let t0 = Instant::now();
        let mut s = Sessions::default();
        let tok = s.create("ann", Role::Operator, "h1", t0);
        assert_eq!(tok.len(), 64);
        assert_ne!(
            tok,
            s.create("ann", Role::Operator, "h1", t0),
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
        let tok = s.create("bob", Role::Viewer, "h2", t0);
        let mut t = t0;
        while t < t0 + LIFETIME - Duration::from_secs(3600) {
            t += Duration::from_secs(3600);
            assert!(s.touch(&tok, t).is_some());
        }
        assert!(s.touch(&tok, t0 + LIFETIME).is_none());
        // A role change ends the session, and so does a password change.
        let tok = s.create("cat", Role::Admin, "h3", t0);
        let dan = s.create("dan", Role::Operator, "h4", t0);
        let keep = s.create("eve", Role::Operator, "h5", t0);
        let gone = s.revoke_changed(|u| match u {
            "cat" => Some((Role::Viewer, "h3".into())),
            "dan" => Some((Role::Operator, "h4-new".into())),
            "eve" => Some((Role::Operator, "h5".into())),
            _ => None,
        });
        assert!(gone.contains(&"cat".to_string()) && gone.contains(&"dan".to_string()));
        assert!(s.touch(&tok, t0).is_none());
        assert!(s.touch(&dan, t0).is_none());
        assert!(
            s.touch(&keep, t0).is_some(),
            "unchanged users keep their session"
        );
    }

    #[test]
    fn a_guesser_waits_longer_and_longer_but_the_user_is_never_locked_out() {
        let t0 = Instant::now();
        let attacker: IpAddr = "10.0.0.66".parse().expect("ip");
        let nurse: IpAddr = "10.0.0.2".parse().expect("ip");
        let mut l = LoginLimiter::default();
        let mut t = t0;
        let mut waits = Vec::new();
        for _ in 0..8 {
            match l.attempt(attacker, "ann", t) {
                Gate::Check { .. } => l.failed(attacker, "ann", t),
                Gate::Throttled { retry_after } => {
                    waits.push(retry_after);
                    t += retry_after;
                    assert!(matches!(l.attempt(attacker, "ann", t), Gate::Check { .. }));
                    l.failed(attacker, "ann", t);
                }
            }
        }
        assert!(waits.windows(2).all(|w| w[1] > w[0]), "growing: {waits:?}");
        assert!(waits.len() >= 4, "{waits:?}");
        // The nurse, elsewhere, is checked at once but for a short, bounded slow-down.
        match l.attempt(nurse, "ann", t) {
            Gate::Check { wait } => assert!(wait > Duration::ZERO && wait <= MAX_USER_DELAY),
            g => panic!("the user was kept out: {g:?}"),
        }
        l.succeeded(nurse, "ann");
        // Other users from the attacker's address are unaffected by the pair.
        assert!(matches!(l.attempt(attacker, "bob", t), Gate::Check { .. }));
        assert!(l.throttled >= 4);
        assert_eq!(pair_delay(FREE_PAIR_FAILURES + 30), MAX_PAIR_DELAY);
    }

    #[test]
    fn an_address_beyond_its_free_attempts_waits_for_the_window() {
        let t0 = Instant::now();
        let ip: IpAddr = "127.0.0.1".parse().expect("ip");
        let ip2: IpAddr = "127.0.0.2".parse().expect("ip");
        let mut l = LoginLimiter::default();
        for i in 0..FREE_PER_IP {
            assert!(matches!(
                l.attempt(ip, &format!("u{i}"), t0),
                Gate::Check { .. }
            ));
        }
        assert!(matches!(l.attempt(ip, "zed", t0), Gate::Throttled { .. }));
        assert!(matches!(l.attempt(ip2, "zed", t0), Gate::Check { .. }));
        assert!(matches!(
            l.attempt(ip, "zed", t0 + WINDOW),
            Gate::Check { .. }
        ));
    }

    #[test]
    fn a_flood_of_names_stays_bounded() {
        let t0 = Instant::now();
        let mut l = LoginLimiter::default();
        for i in 0..(3 * MAX_TRACKED) {
            let ip = IpAddr::from([10, (i >> 16) as u8, (i >> 8) as u8, i as u8]);
            let _ = l.attempt(ip, &format!("u{i}"), t0);
            l.failed(ip, &format!("u{i}"), t0);
        }
        assert!(l.by_ip.len() <= MAX_TRACKED + 1);
        assert!(l.pairs.len() <= MAX_TRACKED + 1);
        assert!(l.failures.len() <= MAX_TRACKED + 1);
    }
}
