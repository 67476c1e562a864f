//! Ward's wire contract: the key-space, the message types, the CBOR envelope and
//! the validation every service applies on receipt (SPEC §2, §7).
//!
//! Services never write key expressions as string literals: they call the
//! builders in [`keys`]. They never decode bytes by hand: they call
//! [`envelope::decode`], which checks size, schema version, finiteness, ranges
//! and that the message belongs on the key it arrived on.

pub mod depth;
pub mod envelope;
pub mod error;
pub mod keys;
pub mod msg;
pub mod seal;

pub use depth::*;
pub use envelope::{decode, encode, peek_stamp, Envelope, Message, SCHEMA_VERSION};
pub use error::{DecodeError, Invalid, RejectReason};
pub use keys::{Id, IdError, KeyError, KeyKind, Keys, ParsedKey, SensorKind};
pub use msg::*;
pub use seal::{PublicKey, Seal, SealError, SealKey, Sealable};
