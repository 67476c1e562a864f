//! The dashboard's users file: TOML, one `[[user]]` per account with an
//! argon2id password hash (PHC string) and a role. Written atomically
//! (temporary file + rename, mode 0600); the server re-reads it when it
//! changes, so `ward user add|remove` takes effect without a restart.

use std::path::{Path, PathBuf};

use argon2::password_hash::{rand_core::OsRng, PasswordHash, PasswordHasher, SaltString};
use argon2::{Argon2, PasswordVerifier};
use serde::{Deserialize, Serialize};

use crate::control::Role;

/// Shortest password `ward user add` accepts.
pub const MIN_PASSWORD_LEN: usize = 8;

#[derive(Debug, thiserror::Error)]
pub enum UsersError {
    #[error("users file {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("users file {path} does not parse: {source}")]
    Parse {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error("users file: {0}")]
    Invalid(String),
    #[error("password hashing failed: {0}")]
    Hash(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct User {
    pub name: String,
    pub role: Role,
    /// argon2id PHC string; never the password.
    pub hash: String,
    /// The password was given to the user (the first admin's, or one an admin
    /// set with `ward user add --temporary`): until they choose their own, the
    /// dashboard lets them do nothing but that, engage an E-stop and log out.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub must_change: bool,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Users {
    #[serde(default, rename = "user")]
    pub users: Vec<User>,
}

/// Usernames: what a person types, kept to a safe alphabet (they end up in
/// Zenoh messages, logs and the audit trail).
pub fn check_username(name: &str) -> Result<(), UsersError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | '@'));
    if ok {
        Ok(())
    } else {
        Err(UsersError::Invalid(format!(
            "username `{name}` must be 1–64 characters of a-z, A-Z, 0-9, '.', '_', '-', '@'"
        )))
    }
}

/// The rule every password meets: at least [`MIN_PASSWORD_LEN`] characters.
pub fn check_password(password: &str) -> Result<(), UsersError> {
    if password.chars().count() < MIN_PASSWORD_LEN {
        return Err(UsersError::Invalid(format!(
            "password must have at least {MIN_PASSWORD_LEN} characters"
        )));
    }
    Ok(())
}

pub fn hash_password(password: &str) -> Result<String, UsersError> {
    let salt = SaltString::generate(&mut OsRng);
    Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|e| UsersError::Hash(e.to_string()))
}

/// Constant-time check of `password` against a PHC hash (false on a broken hash).
pub fn verify_password(hash: &str, password: &str) -> bool {
    match PasswordHash::new(hash) {
        Ok(h) => Argon2::default()
            .verify_password(password.as_bytes(), &h)
            .is_ok(),
        Err(_) => false,
    }
}

/// A random password for the bootstrap admin: 20 characters of an
/// unambiguous alphabet (≈ 115 bits).
pub fn random_password() -> String {
    use rand::Rng;
    const ALPHABET: &[u8] = b"abcdefghijkmnpqrstuvwxyzABCDEFGHJKLMNPQRSTUVWXYZ23456789";
    let mut rng = rand::rng();
    (0..20)
        .map(|_| ALPHABET[rng.random_range(0..ALPHABET.len())] as char)
        .collect()
}

impl Users {
    /// Reads the file; a missing file is an empty user list.
    pub fn load(path: &Path) -> Result<Users, UsersError> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Users::default()),
            Err(source) => {
                return Err(UsersError::Io {
                    path: path.to_path_buf(),
                    source,
                })
            }
        };
        let users: Users = toml::from_str(&text).map_err(|source| UsersError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        for u in &users.users {
            check_username(&u.name)?;
            PasswordHash::new(&u.hash).map_err(|e| {
                UsersError::Invalid(format!("user `{}` has no valid argon2 hash: {e}", u.name))
            })?;
        }
        let mut names: Vec<&str> = users.users.iter().map(|u| u.name.as_str()).collect();
        names.sort_unstable();
        if names.windows(2).any(|w| w[0] == w[1]) {
            return Err(UsersError::Invalid("a username appears twice".into()));
        }
        Ok(users)
    }

    /// Writes the file atomically, readable by its owner only.
    pub fn save(&self, path: &Path) -> Result<(), UsersError> {
        let io = |source| UsersError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let text = format!(
            "# Ward dashboard users: edit with `ward user add|remove|list`.\n{}",
            toml::to_string_pretty(self).map_err(|e| UsersError::Invalid(e.to_string()))?
        );
        let tmp = path.with_extension("toml.tmp");
        {
            use std::io::Write;
            let mut opts = std::fs::OpenOptions::new();
            opts.write(true).create(true).truncate(true);
            #[cfg(unix)]
            {
                use std::os::unix::fs::OpenOptionsExt;
                opts.mode(0o600);
            }
            let mut f = opts.open(&tmp).map_err(io)?;
            f.write_all(text.as_bytes()).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn get(&self, name: &str) -> Option<&User> {
        self.users.iter().find(|u| u.name == name)
    }

    /// Adds a user or replaces the password and role of an existing one (the
    /// password is theirs: no change is asked of them). Returns true when the
    /// user is new.
    pub fn upsert(&mut self, name: &str, role: Role, password: &str) -> Result<bool, UsersError> {
        check_username(name)?;
        check_password(password)?;
        let hash = hash_password(password)?;
        match self.users.iter_mut().find(|u| u.name == name) {
            Some(u) => {
                u.role = role;
                u.hash = hash;
                u.must_change = false;
                Ok(false)
            }
            None => {
                self.users.push(User {
                    name: name.to_string(),
                    role,
                    hash,
                    must_change: false,
                });
                Ok(true)
            }
        }
    }

    /// Asks `name` to choose a new password at their next login (false if no such user).
    pub fn require_change(&mut self, name: &str) -> bool {
        self.users
            .iter_mut()
            .find(|u| u.name == name)
            .map(|u| u.must_change = true)
            .is_some()
    }

    pub fn remove(&mut self, name: &str) -> bool {
        let before = self.users.len();
        self.users.retain(|u| u.name != name);
        self.users.len() != before
    }

    /// Checks a login; the hash is verified even for unknown users (against
    /// a fixed dummy hash) so response time does not reveal who exists.
    pub fn authenticate(&self, name: &str, password: &str) -> Option<Role> {
        match self.get(name) {
            Some(u) if verify_password(&u.hash, password) => Some(u.role),
            Some(_) => None,
            None => {
                let _ = verify_password(dummy_hash(), password);
                None
            }
        }
    }
}

fn dummy_hash() -> &'static str {
    static H: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    H.get_or_init(|| hash_password("not a real password").unwrap_or_default())
}

/// Where [`bootstrap_admin`] leaves the first admin's password: beside the users file.
pub fn admin_password_file(users_file: &Path) -> std::path::PathBuf {
    users_file.with_file_name("admin-password")
}

/// Creates `admin` with a random password when the file has no users, and
/// writes that password to [`admin_password_file`] (owner-only, never to a
/// log); returns that file's path if it did. The admin must change it at the
/// first login.
pub fn bootstrap_admin(path: &Path) -> Result<Option<std::path::PathBuf>, UsersError> {
    let mut users = Users::load(path)?;
    if !users.users.is_empty() {
        return Ok(None);
    }
    let pw = random_password();
    let file = admin_password_file(path);
    let io = |source| UsersError::Io {
        path: file.clone(),
        source,
    };
    if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    // A file left by an earlier first start whose users file is gone says nothing true now.
    match std::fs::remove_file(&file) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(e)),
        _ => {}
    }
    {
        use std::io::Write;
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            opts.mode(0o600);
        }
        let mut f = opts.open(&file).map_err(io)?;
        f.write_all(format!("{pw}\n").as_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
    }
    users.upsert("admin", Role::Admin, &pw)?;
    users.require_change("admin");
    users.save(path)?;
    Ok(Some(file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_verify_remove_roundtrip() {
        let dir = std::env::temp_dir().join(format!("ward-users-{}", std::process::id()));
        let path = dir.join("users.toml");
        let _ = std::fs::remove_file(&path);
        let file = bootstrap_admin(&path).expect("bootstrap").expect("created");
        let pw = std::fs::read_to_string(&file).expect("password file");
        let pw = pw.trim_end().to_string();
        assert_eq!(pw.len(), 20);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&file).expect("meta").permissions().mode();
            assert_eq!(mode & 0o777, 0o600, "owner-only");
        }
        assert!(
            bootstrap_admin(&path).expect("again").is_none(),
            "only once"
        );
        let mut u = Users::load(&path).expect("load");
        assert!(
            u.get("admin").expect("admin").must_change,
            "the first admin must choose a password"
        );
        assert_eq!(u.authenticate("admin", &pw), Some(Role::Admin));
        assert_eq!(u.authenticate("admin", "wrong-password"), None);
        assert_eq!(u.authenticate("nobody", &pw), None);
        assert!(u.upsert("nurse", Role::Viewer, "short").is_err());
        assert!(u.upsert("bad name", Role::Viewer, "long enough").is_err());
        assert!(u.upsert("nurse", Role::Viewer, "long enough").expect("add"));
        assert!(u.require_change("nurse") && !u.require_change("nobody"));
        assert!(text_of(&u).contains("must_change = true"));
        assert!(!u
            .upsert("nurse", Role::Operator, "longer enough")
            .expect("update"));
        u.save(&path).expect("save");
        let text = std::fs::read_to_string(&path).expect("read");
        assert!(text.contains("$argon2id$"), "hashes, not passwords: {text}");
        assert!(!text.contains("longer enough"));
        let mut u = Users::load(&path).expect("reload");
        assert_eq!(
            u.authenticate("nurse", "longer enough"),
            Some(Role::Operator)
        );
        assert!(
            !u.get("nurse").expect("nurse").must_change,
            "a password set by upsert is the user's"
        );
        assert!(u.remove("nurse"));
        assert!(!u.remove("nurse"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).expect("meta").permissions().mode();
            assert_eq!(mode & 0o077, 0, "users file is private");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn text_of(u: &Users) -> String {
        toml::to_string(u).expect("toml")
    }

    #[test]
    fn broken_files_are_typed_errors() {
        let dir = std::env::temp_dir().join(format!("ward-users-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("u.toml");
        std::fs::write(
            &p,
            "[[user]]\nname = \"a\"\nrole = \"admin\"\nhash = \"plain\"\n",
        )
        .expect("w");
        assert!(matches!(Users::load(&p), Err(UsersError::Invalid(_))));
        std::fs::write(&p, "not toml [[[").expect("w");
        assert!(matches!(Users::load(&p), Err(UsersError::Parse { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
