//! Who holds which key ([`Trust`]), and keys on disk (`ward keys`): a
//! private key per signer (PKCS#8 PEM, owner-only), and folders of the public
//! keys a service trusts (SPKI PEM, one `<name>.pub` per key). Both formats
//! are openssl's, so `openssl genpkey -algorithm ed25519` makes a key `ward`
//! reads.
//!
//! Three kinds of signer: an operator station (its teleop gateway seals E-stop
//! releases and mode changes; robots trust it), the learner (seals policies;
//! robots trust it) and each robot (seals its experience; the learner trusts
//! it under the robot's id, so one robot's key cannot speak for another).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use ward_proto::{Id, PublicKey, SealKey};

/// The keys of a trial's services. Each one not given falls back to a key
/// made for this process, trusted only by this process's services: one
/// process (`ward up`, `ward eval`) just works, and a service of a
/// deployment left without a key or a trust folder trusts nobody else.
#[derive(Debug, Clone)]
pub struct Trust {
    local: [SealKey; 3],
    pub operator_key: Option<SealKey>,
    pub trusted_operators: Option<Vec<PublicKey>>,
    pub learner_key: Option<SealKey>,
    pub trusted_learners: Option<Vec<PublicKey>>,
    pub robot_key: Option<SealKey>,
    /// By robot id.
    pub trusted_robots: Option<BTreeMap<Id, PublicKey>>,
}

impl Default for Trust {
    fn default() -> Self {
        Trust {
            local: [generate(), generate(), generate()],
            operator_key: None,
            trusted_operators: None,
            learner_key: None,
            trusted_learners: None,
            robot_key: None,
            trusted_robots: None,
        }
    }
}

impl Trust {
    pub fn operator_key(&self) -> SealKey {
        self.operator_key
            .clone()
            .unwrap_or_else(|| self.local[0].clone())
    }
    pub fn trusted_operators(&self) -> Vec<PublicKey> {
        self.trusted_operators
            .clone()
            .unwrap_or_else(|| vec![self.local[0].public()])
    }
    pub fn learner_key(&self) -> SealKey {
        self.learner_key
            .clone()
            .unwrap_or_else(|| self.local[1].clone())
    }
    pub fn trusted_learners(&self) -> Vec<PublicKey> {
        self.trusted_learners
            .clone()
            .unwrap_or_else(|| vec![self.local[1].public()])
    }
    pub fn robot_key(&self) -> SealKey {
        self.robot_key
            .clone()
            .unwrap_or_else(|| self.local[2].clone())
    }
    /// The robots the learner trusts; one process: `robots`, each with this
    /// process's key (the robots of one process share its one robot key).
    pub fn trusted_robots(&self, robots: &[Id]) -> BTreeMap<Id, PublicKey> {
        self.trusted_robots.clone().unwrap_or_else(|| {
            robots
                .iter()
                .map(|r| (r.clone(), self.local[2].public()))
                .collect()
        })
    }
}

/// Every `<robot>.pub` in `dir`, by robot id (the file's stem).
pub fn load_trusted_robots(dir: &Path) -> anyhow::Result<BTreeMap<Id, PublicKey>> {
    let mut out = BTreeMap::new();
    for p in pub_files(dir)? {
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let id = Id::new(stem)
            .with_context(|| format!("{}: the file's name is the robot's id", p.display()))?;
        out.insert(id, load_public(&p)?);
    }
    Ok(out)
}

fn pub_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("read {}", dir.display()))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pub"))
        .collect();
    paths.sort();
    Ok(paths)
}

/// A new key from the OS's random source.
pub fn generate() -> SealKey {
    SealKey::from_secret(rand::random())
}

/// Writes a new key pair `dir/<name>.key` (0600, never over an existing
/// file) and `dir/<name>.pub`; returns their paths and the public key.
pub fn write_new(dir: &Path, name: &str) -> anyhow::Result<(PathBuf, PathBuf, PublicKey)> {
    ward_proto::Id::new(name).with_context(|| format!("key name `{name}`"))?;
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let key = generate();
    let (kpath, ppath) = (
        dir.join(format!("{name}.key")),
        dir.join(format!("{name}.pub")),
    );
    write_private(&kpath, &key.to_pem())?;
    std::fs::write(&ppath, key.public().to_pem())
        .with_context(|| format!("write {}", ppath.display()))?;
    Ok((kpath, ppath, key.public()))
}

fn write_private(path: &Path, pem: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
    let mut f = o.open(path).with_context(|| {
        format!(
            "create {} (an existing key is never overwritten)",
            path.display()
        )
    })?;
    f.write_all(pem.as_bytes())
        .and_then(|()| f.sync_all())
        .with_context(|| format!("write {}", path.display()))
}

/// An operator's private key file.
pub fn load_key(path: &Path) -> anyhow::Result<SealKey> {
    let pem = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)?.permissions().mode();
        if mode & 0o077 != 0 {
            tracing::warn!(path = %path.display(), mode = format!("{:o}", mode & 0o777), "operator key is readable by others: chmod 600 it");
        }
    }
    SealKey::from_pem(&pem).with_context(|| path.display().to_string())
}

/// A public key file (or the public half of a private key file).
pub fn load_public(path: &Path) -> anyhow::Result<PublicKey> {
    let pem = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    match PublicKey::from_pem(&pem) {
        Ok(p) => Ok(p),
        Err(e) => SealKey::from_pem(&pem)
            .map(|k| k.public())
            .map_err(|_| e)
            .with_context(|| path.display().to_string()),
    }
}

/// Every `*.pub` key in `dir`: the operators a robot trusts. A file that
/// is not a key is an error naming it (a typo must not silently trust fewer).
pub fn load_trusted(dir: &Path) -> anyhow::Result<Vec<PublicKey>> {
    pub_files(dir)?.iter().map(|p| load_public(p)).collect()
}

/// Registers the public key in `key_file` with a trust folder `dir` as
/// `dir/<name>.pub` (a robot's key: named by the robot's id); refuses to replace a different key under that name.
pub fn trust(key_file: &Path, dir: &Path, name: &str) -> anyhow::Result<(PathBuf, PublicKey)> {
    ward_proto::Id::new(name).with_context(|| format!("key name `{name}`"))?;
    let key = load_public(key_file)?;
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let path = dir.join(format!("{name}.pub"));
    if path.exists() {
        let old = load_public(&path)?;
        if old != key {
            bail!(
                "{} already holds another key ({}); remove it first to rotate",
                path.display(),
                old.id()
            );
        }
        return Ok((path, key));
    }
    std::fs::write(&path, key.to_pem()).with_context(|| format!("write {}", path.display()))?;
    Ok((path, key))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_key_is_private_loads_back_and_registers_once() {
        let dir = std::env::temp_dir().join(format!("ward-keys-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (k, p, public) = write_new(&dir, "station-1").expect("new");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&k).expect("meta").permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        assert!(
            write_new(&dir, "station-1").is_err(),
            "never overwrites a key"
        );
        assert_eq!(load_key(&k).expect("key").public(), public);
        assert_eq!(load_public(&p).expect("pub"), public);
        let trust_dir = dir.join("trust");
        trust(&p, &trust_dir, "station-1").expect("trust");
        trust(&k, &trust_dir, "station-1").expect("same key again is fine");
        let (_, _, other) = write_new(&dir, "station-2").expect("new");
        assert!(trust(&dir.join("station-2.pub"), &trust_dir, "station-1").is_err());
        trust(&dir.join("station-2.pub"), &trust_dir, "station-2").expect("trust 2");
        assert_eq!(
            load_trusted(&trust_dir).expect("trusted"),
            vec![public, other]
        );
        std::fs::write(trust_dir.join("junk.pub"), "not a key").expect("junk");
        assert!(load_trusted(&trust_dir).is_err());
        let robots = dir.join("robots");
        trust(&p, &robots, "r1").expect("robot key");
        let by_id = load_trusted_robots(&robots).expect("robots");
        assert_eq!(by_id.get(&Id::new("r1").expect("id")), Some(&public));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
