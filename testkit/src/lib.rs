//! Helpers the workspace's tests share. [`python_venv`]: a Python venv with
//! packages from PyPI, for tests that check Ward against a Python tool
//! (Gymnasium, an OpenAPI validator, a Zenoh client in another language).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

/// How long a test waits for another test process installing the same venv.
const INSTALL_WAIT: Duration = Duration::from_secs(900);
/// A lock file older than this was left by a killed install.
const STALE_LOCK: Duration = Duration::from_secs(1200);

fn run(cmd: &mut Command) -> Result<(), String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{cmd:?} failed: {}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The Python of the venv `<workspace>/target/<name>`, created once with
/// `python3 -m venv` and `pip install packages` under a lock file, so test
/// processes running at once do not race. `override_var`, when set in the
/// environment, names a Python to use instead. An error says why: a test
/// that gets one must fail, since a silent pass would hide that nothing was
/// checked.
pub fn python_venv(name: &str, packages: &[&str], override_var: &str) -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var(override_var) {
        return Ok(PathBuf::from(p));
    }
    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target");
    let venv = target.join(name);
    let python = venv.join("bin/python");
    let ready = venv.join(".ward-ready");
    let lock = target.join(format!("{name}.lock"));
    std::fs::create_dir_all(&target).map_err(|e| format!("create {target:?}: {e}"))?;
    let deadline = Instant::now() + INSTALL_WAIT;
    loop {
        if ready.exists() {
            return Ok(python);
        }
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(_) => {
                let res = (|| {
                    run(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
                    run(Command::new(&python)
                        .args(["-m", "pip", "install", "-q"])
                        .args(packages))?;
                    std::fs::write(&ready, b"ok").map_err(|e| e.to_string())
                })();
                let _ = std::fs::remove_file(&lock);
                res.map_err(|e| {
                    format!("setting up the venv {venv:?} ({packages:?}) failed: {e}")
                })?;
                return Ok(python);
            }
            Err(_) => {
                let age = std::fs::metadata(&lock)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| SystemTime::now().duration_since(t).ok());
                if age.is_some_and(|a| a > STALE_LOCK) {
                    let _ = std::fs::remove_file(&lock);
                }
                if Instant::now() > deadline {
                    return Err(format!("timed out waiting for {lock:?}"));
                }
                std::thread::sleep(Duration::from_millis(500));
            }
        }
    }
}
