//! `openapi.yaml` is a valid OpenAPI document as `openapi-spec-validator`
//! (PyPI) judges it: the Rust tests read it with a YAML parser but do not
//! know the OpenAPI schema, so a stray key (e.g. a plain description with a
//! comma inside a flow mapping) would pass them.
//!
//! Python comes from `WARD_OPENAPI_PYTHON` if set, else the venv
//! `<workspace>/target/openapi-venv` ([`ward_testkit::python_venv`]). If
//! neither works the test FAILS with the reason: a silent pass would hide
//! that the document was never validated.

use std::path::Path;
use std::process::Command;

#[test]
fn openapi_yaml_passes_openapi_spec_validator() {
    let python = ward_testkit::python_venv(
        "openapi-venv",
        &["openapi-spec-validator~=0.9"],
        "WARD_OPENAPI_PYTHON",
    )
    .unwrap_or_else(|e| {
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
