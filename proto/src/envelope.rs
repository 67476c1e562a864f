//! The CBOR envelope every payload travels in, and the one decode path that
//! validates it (size, schema version, shape, finiteness, ranges, key).

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::error::{DecodeError, Invalid};
use crate::keys::{KeyKind, Keys};

/// The wire schema this build speaks. Bumped on any incompatible change.
pub const SCHEMA_VERSION: u16 = 1;
/// Longest `src` accepted in an envelope.
pub const MAX_SRC_LEN: usize = 64;

/// `{ v, src, seq, stamp_s, body }` as a CBOR map.
///
/// - `v`: schema version ([`SCHEMA_VERSION`]);
/// - `src`: the publishing service instance (e.g. `robot-agent/r1`);
/// - `seq`: per (`src`, key) counter starting at 0, so receivers can detect gaps;
/// - `stamp_s`: send time on the Ward clock (simulated seconds in simulation,
///   Unix seconds in a deployment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope<T> {
    pub v: u16,
    pub src: String,
    pub seq: u64,
    pub stamp_s: f64,
    pub body: T,
}

/// A message type: its name, its size limit, its checks, and the keys it may travel on.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: &'static str;
    /// Largest encoded envelope accepted for this kind.
    const MAX_BYTES: usize = 16 * 1024;

    /// Finiteness and range checks on the decoded body.
    fn validate(&self) -> Result<(), Invalid>;

    /// Whether this message may arrive on a key of `kind`; `Err` says why not.
    fn check_key(&self, kind: &KeyKind) -> Result<(), String>;
}

/// Encodes `body` in an envelope.
pub fn encode<T: Message>(src: &str, seq: u64, stamp_s: f64, body: &T) -> Vec<u8> {
    #[derive(Serialize)]
    struct Out<'a, T> {
        v: u16,
        src: &'a str,
        seq: u64,
        stamp_s: f64,
        body: &'a T,
    }
    let mut buf = Vec::with_capacity(256);
    // Writing CBOR into a Vec cannot fail for our plain data types; an error
    // here would be a bug in a Serialize impl, so it is surfaced loudly.
    ciborium::into_writer(
        &Out {
            v: SCHEMA_VERSION,
            src,
            seq,
            stamp_s,
            body,
        },
        &mut buf,
    )
    .expect("CBOR encoding into a Vec is infallible for Ward messages");
    buf
}

#[derive(Deserialize)]
struct RawEnvelope {
    v: u16,
    #[allow(dead_code)]
    src: String,
    #[allow(dead_code)]
    seq: u64,
    #[allow(dead_code)]
    stamp_s: f64,
    #[allow(dead_code)]
    body: ciborium::Value,
}

/// The envelope's stamp alone, its body skipped and unchecked (none: not an
/// envelope): for a runner that only needs to know when a message was sent,
/// the receiving task still decodes and judges the message itself.
pub fn peek_stamp(bytes: &[u8]) -> Option<f64> {
    #[derive(Deserialize)]
    struct Stamp {
        stamp_s: f64,
    }
    ciborium::from_reader::<Stamp, _>(bytes)
        .ok()
        .map(|s| s.stamp_s)
}

/// Decodes and validates bytes that arrived on `key`.
pub fn decode<T: Message>(key: &str, bytes: &[u8]) -> Result<Envelope<T>, DecodeError> {
    if bytes.len() > T::MAX_BYTES {
        return Err(DecodeError::Oversized {
            kind: T::KIND,
            len: bytes.len(),
            max: T::MAX_BYTES,
        });
    }
    let env: Envelope<T> = match ciborium::from_reader(bytes) {
        Ok(env) => env,
        Err(e) => return Err(classify(T::KIND, bytes, e.to_string())),
    };
    if env.v != SCHEMA_VERSION {
        return Err(DecodeError::UnknownVersion {
            got: env.v,
            want: SCHEMA_VERSION,
        });
    }
    if env.src.is_empty() || env.src.len() > MAX_SRC_LEN {
        return Err(DecodeError::BadEnvelope {
            field: "src",
            why: format!("length {} not in 1..={MAX_SRC_LEN}", env.src.len()),
        });
    }
    if !env.stamp_s.is_finite() {
        return Err(DecodeError::Invalid {
            kind: T::KIND,
            source: Invalid::NonFinite { field: "stamp_s" },
        });
    }
    env.body.validate().map_err(|source| DecodeError::Invalid {
        kind: T::KIND,
        source,
    })?;
    let parsed = Keys::parse(key).map_err(|e| DecodeError::KeyMismatch {
        key: key.to_string(),
        kind: T::KIND,
        why: e.why,
    })?;
    env.body
        .check_key(&parsed.kind)
        .map_err(|why| DecodeError::KeyMismatch {
            key: key.to_string(),
            kind: T::KIND,
            why,
        })?;
    Ok(env)
}

/// Tells apart "not an envelope", "an envelope of another version" and "an
/// envelope whose body has the wrong shape" once the typed decode failed.
fn classify(kind: &'static str, bytes: &[u8], typed_err: String) -> DecodeError {
    match ciborium::from_reader::<RawEnvelope, _>(bytes) {
        Err(e) => DecodeError::Malformed(e.to_string()),
        Ok(raw) if raw.v != SCHEMA_VERSION => DecodeError::UnknownVersion {
            got: raw.v,
            want: SCHEMA_VERSION,
        },
        Ok(_) => DecodeError::WrongShape {
            kind,
            why: typed_err,
        },
    }
}
