//! The JSON bodies the dashboard's API takes, and the checks on them that
//! need nothing but the body. Plain serde types with no other dependency, so
//! the fuzz targets (`fuzz/`) build this very file.

use serde::Deserialize;

/// Longest username accepted at login, bytes.
pub const MAX_USERNAME: usize = 64;
/// Longest password accepted at login, bytes (argon2 hashes any length: bound the work).
pub const MAX_PASSWORD: usize = 1024;

#[derive(Debug, Deserialize)]
pub struct LoginReq {
    pub username: String,
    pub password: String,
}

impl LoginReq {
    pub fn check(&self) -> Result<(), &'static str> {
        if self.username.len() > MAX_USERNAME || self.password.len() > MAX_PASSWORD {
            return Err("username or password too long");
        }
        Ok(())
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedReq {
    pub v_mps: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeReq {
    pub mode: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalReq {
    pub goal: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EStopReq {
    pub engaged: bool,
    pub reason: Option<String>,
    /// A robot of the fleet, or `all`; none: the robot this dashboard drives.
    #[serde(default)]
    pub robot: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PasswordReq {
    pub current: String,
    pub new: String,
}

impl PasswordReq {
    pub fn check(&self) -> Result<(), &'static str> {
        if self.current.len() > MAX_PASSWORD || self.new.len() > MAX_PASSWORD {
            return Err("password too long");
        }
        if self.current == self.new {
            return Err("the new password must differ from the current one");
        }
        Ok(())
    }
}
