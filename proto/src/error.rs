//! Typed errors for decoding and validation, and the small set of reasons a
//! service counts rejections by (SPEC §7: "rejected with a counted, logged reason").

use thiserror::Error;

/// Why a message's content is unacceptable even though it decoded.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Invalid {
    #[error("field `{field}` is not a finite number")]
    NonFinite { field: &'static str },
    #[error("field `{field}` = {value} is outside [{min}, {max}]")]
    OutOfRange {
        field: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("field `{field}` is too long ({len} > {max})")]
    TooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
    #[error("field `{field}`: {why}")]
    Bad { field: &'static str, why: String },
}

/// Everything that can go wrong turning bytes received on a key into a message.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DecodeError {
    #[error("payload of {len} bytes exceeds the {max}-byte limit for {kind}")]
    Oversized {
        kind: &'static str,
        len: usize,
        max: usize,
    },
    #[error("payload is not a valid CBOR envelope: {0}")]
    Malformed(String),
    #[error("schema version {got} is not supported (this build speaks {want})")]
    UnknownVersion { got: u16, want: u16 },
    #[error("body does not match message kind {kind}: {why}")]
    WrongShape { kind: &'static str, why: String },
    #[error("invalid {kind}: {source}")]
    Invalid {
        kind: &'static str,
        #[source]
        source: Invalid,
    },
    #[error("key `{key}` does not carry {kind} messages: {why}")]
    KeyMismatch {
        key: String,
        kind: &'static str,
        why: String,
    },
    #[error("envelope field `{field}`: {why}")]
    BadEnvelope { field: &'static str, why: String },
}

/// The coarse reason a rejection is counted under; stable names for metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    Oversized,
    Malformed,
    UnknownVersion,
    WrongShape,
    NonFinite,
    OutOfRange,
    KeyMismatch,
    BadEnvelope,
    /// Decoded and valid, but stale or duplicated (sequence number not increasing).
    Sequence,
    /// Decoded and valid, but without the authority it needs: an unsealed,
    /// forged, replayed or out-of-date release or mode change.
    Unauthorized,
}

impl RejectReason {
    pub const ALL: [RejectReason; 10] = [
        RejectReason::Oversized,
        RejectReason::Malformed,
        RejectReason::UnknownVersion,
        RejectReason::WrongShape,
        RejectReason::NonFinite,
        RejectReason::OutOfRange,
        RejectReason::KeyMismatch,
        RejectReason::BadEnvelope,
        RejectReason::Sequence,
        RejectReason::Unauthorized,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::Oversized => "oversized",
            RejectReason::Malformed => "malformed",
            RejectReason::UnknownVersion => "unknown_version",
            RejectReason::WrongShape => "wrong_shape",
            RejectReason::NonFinite => "non_finite",
            RejectReason::OutOfRange => "out_of_range",
            RejectReason::KeyMismatch => "key_mismatch",
            RejectReason::BadEnvelope => "bad_envelope",
            RejectReason::Sequence => "sequence",
            RejectReason::Unauthorized => "unauthorized",
        }
    }
}

impl DecodeError {
    pub fn reason(&self) -> RejectReason {
        match self {
            DecodeError::Oversized { .. } => RejectReason::Oversized,
            DecodeError::Malformed(_) => RejectReason::Malformed,
            DecodeError::UnknownVersion { .. } => RejectReason::UnknownVersion,
            DecodeError::WrongShape { .. } => RejectReason::WrongShape,
            DecodeError::Invalid {
                source: Invalid::NonFinite { .. },
                ..
            } => RejectReason::NonFinite,
            DecodeError::Invalid { .. } => RejectReason::OutOfRange,
            DecodeError::KeyMismatch { .. } => RejectReason::KeyMismatch,
            DecodeError::BadEnvelope { .. } => RejectReason::BadEnvelope,
        }
    }
}

/// Checks used by every message's `validate`.
pub mod check {
    use super::Invalid;

    pub fn finite(field: &'static str, v: f64) -> Result<(), Invalid> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(Invalid::NonFinite { field })
        }
    }

    pub fn range(field: &'static str, v: f64, min: f64, max: f64) -> Result<(), Invalid> {
        finite(field, v)?;
        if v < min || v > max {
            return Err(Invalid::OutOfRange {
                field,
                value: v,
                min,
                max,
            });
        }
        Ok(())
    }

    pub fn len(field: &'static str, len: usize, max: usize) -> Result<(), Invalid> {
        if len > max {
            return Err(Invalid::TooLong { field, len, max });
        }
        Ok(())
    }
}
