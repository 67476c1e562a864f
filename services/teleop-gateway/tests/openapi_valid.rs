//! `openapi.yaml` is a valid OpenAPI document as `openapi-spec-validator`
//! (PyPI) judges it: the Rust tests read it with a YAML parser but do not
//! know the OpenAPI schema, so a stray key (e.g. a plain description with a
//! comma inside a flow mapping) would pass them.
//!
//! Python comes from `WARD_OPENAPI_PYTHON` if set, else a venv at
//! `<workspace>/target/openapi-venv` created once (`python3 -m venv` +
//! `pip install openapi-spec-validator`) under a lock file so parallel test
//! runs don't race. If neither works the test FAILS with the reason: a silent
//! pass would hide that the document was never validated.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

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

fn validator_python() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("WARD_OPENAPI_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target");
    let venv = target.join("openapi-venv");
    let python = venv.join("bin/python");
    let ready = venv.join(".ward-ready");
    let lock = target.join("openapi-venv.lock");
    std::fs::create_dir_all(&target).map_err(|e| format!("create {target:?}: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs(900);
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
                    // Within one major series the CLI and its exit status stay the same.
                    run(Command::new(&python).args([
                        "-m",
                        "pip",
                        "install",
                        "-q",
                        "openapi-spec-validator~=0.9",
                    ]))?;
                    std::fs::write(&ready, b"ok").map_err(|e| e.to_string())
                })();
                let _ = std::fs::remove_file(&lock);
                res.map_err(|e| {
                    format!("setting up the openapi-spec-validator venv at {venv:?} failed: {e}")
                })?;
                return Ok(python);
            }
            Err(_) => {
                // Another test process is installing; a lock older than 20 min is stale.
                let age = std::fs::metadata(&lock)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| SystemTime::now().duration_since(t).ok());
                if age.is_some_and(|a| a > Duration::from_secs(1200)) {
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

#[test]
fn openapi_yaml_passes_openapi_spec_validator() {
    let python = validator_python().unwrap_or_else(|e| {
        panic!("openapi-spec-validator unavailable (set WARD_OPENAPI_PYTHON or allow PyPI): {e}")
    });
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi.yaml");
    let out = Command::new(&python)
        .args(["-m", "openapi_spec_validator"])
        .arg(&spec)
        .output()
        .unwrap_or_else(|e| panic!("cannot start {python:?}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "openapi-spec-validator rejects {spec:?} ({}):\n{stdout}\n{stderr}",
        out.status
    );
    println!("{}", stdout.trim());
}
