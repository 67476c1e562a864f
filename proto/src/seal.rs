//! Seals: an Ed25519 signature on a message, by a key its receiver pins.
//!
//! The robot obeys a stop from anyone, but gives motion authority back (an
//! E-stop release, a mode change) only on a message sealed by an operator key
//! it trusts. The signature covers a domain tag, the message kind, the signer's
//! key, a nonce and the whole body except the seal itself, so a seal cannot be
//! moved to another message, another kind or another robot, and a receiver that
//! remembers nonces refuses a replay. The keys are PKCS#8 / SPKI PEM, the
//! format `openssl genpkey -algorithm ed25519` writes.

use ed25519_dalek::pkcs8::{DecodePrivateKey, DecodePublicKey, EncodePrivateKey, EncodePublicKey};
use ed25519_dalek::{Signature, Signer as _, SigningKey, VerifyingKey};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::envelope::Message;
use crate::error::Invalid;

/// What every signature starts with: a seal of this scheme signs nothing else.
pub const SEAL_DOMAIN: &str = "ward-seal-v1";
/// Random bytes in a nonce.
pub const NONCE_BYTES: usize = 16;

/// A signature on the message that carries it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Seal {
    /// The signer's public key: 32 bytes, 64 lowercase hex digits.
    pub key: String,
    /// Never used twice by a signer: [`NONCE_BYTES`] random bytes, hex.
    pub nonce: String,
    /// Ed25519 over [`sealed_bytes`]: 64 bytes, hex.
    pub sig: String,
}

impl Seal {
    /// Exact lengths in lowercase hex: one spelling per seal, so a changed
    /// spelling is a changed (refused) message, never the same seal again.
    pub fn validate(&self) -> Result<(), Invalid> {
        for (field, v, len) in [
            ("seal.key", &self.key, 64),
            ("seal.nonce", &self.nonce, 2 * NONCE_BYTES),
            ("seal.sig", &self.sig, 128),
        ] {
            if v.len() != len
                || !v
                    .bytes()
                    .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
            {
                return Err(Invalid::Bad {
                    field,
                    why: format!("want {len} lowercase hex digits"),
                });
            }
        }
        Ok(())
    }
}

/// A message that may carry a seal.
pub trait Sealable: Message + Clone {
    fn seal(&self) -> Option<&Seal>;
    fn seal_mut(&mut self) -> &mut Option<Seal>;
}

/// [`Sealable`] for messages whose seal is their field `seal: Option<Seal>`.
macro_rules! sealed_in_field {
    ($($t:ty),+ $(,)?) => {
        $(impl $crate::seal::Sealable for $t {
            fn seal(&self) -> Option<&$crate::seal::Seal> {
                self.seal.as_ref()
            }
            fn seal_mut(&mut self) -> &mut Option<$crate::seal::Seal> {
                &mut self.seal
            }
        })+
    };
}
pub(crate) use sealed_in_field;

/// Why a seal does not hold.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SealError {
    #[error("not sealed")]
    Unsigned,
    #[error("malformed seal: {0}")]
    Malformed(&'static str),
    #[error("sealed by key {0}, which is not trusted here")]
    UnknownKey(String),
    #[error("the signature does not match the message (forged or altered)")]
    Forged,
}

/// The bytes a seal signs: `[domain, kind, key, nonce, bound, body without
/// its seal]` in CBOR. `bound` ties the seal to where the message travels
/// (e.g. an experience batch's stream and number; empty for most kinds).
pub fn sealed_bytes<T: Sealable>(msg: &T, key_hex: &str, nonce_hex: &str, bound: &str) -> Vec<u8> {
    let mut bare = msg.clone();
    *bare.seal_mut() = None;
    let mut buf = Vec::with_capacity(256);
    ciborium::into_writer(
        &(SEAL_DOMAIN, T::KIND, key_hex, nonce_hex, bound, &bare),
        &mut buf,
    )
    .expect("CBOR encoding into a Vec is infallible for Ward messages");
    buf
}

/// A private key that seals messages.
#[derive(Clone)]
pub struct SealKey(SigningKey);

impl std::fmt::Debug for SealKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SealKey({})", self.public().id())
    }
}

/// A key file that could not be read as an Ed25519 key.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("not an Ed25519 {what} in PEM: {why}")]
pub struct KeyFormatError {
    pub what: &'static str,
    pub why: String,
}

impl SealKey {
    /// The key of these 32 secret bytes (callers draw them from the OS's random source).
    pub fn from_secret(secret: [u8; 32]) -> Self {
        SealKey(SigningKey::from_bytes(&secret))
    }

    /// PKCS#8 PEM (`-----BEGIN PRIVATE KEY-----`).
    pub fn from_pem(pem: &str) -> Result<Self, KeyFormatError> {
        SigningKey::from_pkcs8_pem(pem)
            .map(SealKey)
            .map_err(|e| KeyFormatError {
                what: "private key",
                why: e.to_string(),
            })
    }

    pub fn to_pem(&self) -> String {
        self.0
            .to_pkcs8_pem(Default::default())
            .map(|p| p.to_string())
            .expect("an Ed25519 key always encodes as PKCS#8")
    }

    pub fn public(&self) -> PublicKey {
        PublicKey(self.0.verifying_key())
    }

    /// Seals `msg` with this key and `nonce` (replacing any seal it had).
    pub fn seal<T: Sealable>(&self, msg: &mut T, nonce: [u8; NONCE_BYTES]) {
        self.seal_bound(msg, nonce, "")
    }

    /// [`SealKey::seal`], the seal also tied to `bound` ([`sealed_bytes`]).
    pub fn seal_bound<T: Sealable>(&self, msg: &mut T, nonce: [u8; NONCE_BYTES], bound: &str) {
        let key = self.public().id();
        let nonce = hex::encode(nonce);
        let sig = self.0.sign(&sealed_bytes(msg, &key, &nonce, bound));
        *msg.seal_mut() = Some(Seal {
            key,
            nonce,
            sig: hex::encode(sig.to_bytes()),
        });
    }

    /// Signs raw bytes (for payloads that are not [`Sealable`] messages).
    pub fn sign(&self, bytes: &[u8]) -> [u8; 64] {
        self.0.sign(bytes).to_bytes()
    }
}

/// A public key a receiver pins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PublicKey(VerifyingKey);

impl PublicKey {
    /// Its 32 bytes as 64 lowercase hex digits: how seals name their signer.
    pub fn id(&self) -> String {
        hex::encode(self.0.as_bytes())
    }

    pub fn from_id(id: &str) -> Result<Self, KeyFormatError> {
        let bad = |why: String| KeyFormatError {
            what: "public key id",
            why,
        };
        let bytes: [u8; 32] = hex::decode(id)
            .map_err(|e| bad(e.to_string()))?
            .try_into()
            .map_err(|_| bad("not 32 bytes".into()))?;
        VerifyingKey::from_bytes(&bytes)
            .map(PublicKey)
            .map_err(|e| bad(e.to_string()))
    }

    /// SPKI PEM (`-----BEGIN PUBLIC KEY-----`).
    pub fn from_pem(pem: &str) -> Result<Self, KeyFormatError> {
        VerifyingKey::from_public_key_pem(pem)
            .map(PublicKey)
            .map_err(|e| KeyFormatError {
                what: "public key",
                why: e.to_string(),
            })
    }

    pub fn to_pem(&self) -> String {
        self.0
            .to_public_key_pem(Default::default())
            .expect("an Ed25519 key always encodes as SPKI")
    }

    /// Checks a raw signature made by [`SealKey::sign`].
    pub fn verify_bytes(&self, bytes: &[u8], sig: &[u8; 64]) -> Result<(), SealError> {
        self.0
            .verify_strict(bytes, &Signature::from_bytes(sig))
            .map_err(|_| SealError::Forged)
    }
}

/// Checks `msg`'s seal against the `trusted` keys; the nonce it carries on success.
pub fn verify<T: Sealable>(msg: &T, trusted: &[PublicKey]) -> Result<[u8; NONCE_BYTES], SealError> {
    verify_bound(msg, trusted, "")
}

/// [`verify`] for a seal tied to `bound`.
pub fn verify_bound<T: Sealable>(
    msg: &T,
    trusted: &[PublicKey],
    bound: &str,
) -> Result<[u8; NONCE_BYTES], SealError> {
    let seal = msg.seal().ok_or(SealError::Unsigned)?;
    let key = trusted
        .iter()
        .find(|k| k.id() == seal.key)
        .ok_or_else(|| SealError::UnknownKey(seal.key.clone()))?;
    let nonce: [u8; NONCE_BYTES] = hex::decode(&seal.nonce)
        .ok()
        .and_then(|n| n.try_into().ok())
        .ok_or(SealError::Malformed("nonce is not 16 bytes of hex"))?;
    let sig: [u8; 64] = hex::decode(&seal.sig)
        .ok()
        .and_then(|s| s.try_into().ok())
        .ok_or(SealError::Malformed("signature is not 64 bytes of hex"))?;
    key.verify_bytes(&sealed_bytes(msg, &seal.key, &seal.nonce, bound), &sig)?;
    Ok(nonce)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EStop, Id};

    fn release(at: f64) -> EStop {
        EStop {
            robot: Id::new("r1").expect("id"),
            engaged: false,
            operator: "nurse".into(),
            issued_at_s: at,
            reason: String::new(),
            seal: None,
        }
    }

    #[test]
    fn a_seal_holds_only_on_its_own_message_and_for_a_trusted_key() {
        let k = SealKey::from_secret([7; 32]);
        let other = SealKey::from_secret([8; 32]);
        let trusted = [k.public()];
        let mut m = release(10.0);
        assert_eq!(verify(&m, &trusted), Err(SealError::Unsigned));
        k.seal(&mut m, [1; NONCE_BYTES]);
        assert_eq!(verify(&m, &trusted), Ok([1; NONCE_BYTES]));
        // Any edit of the body, the nonce or the key breaks it.
        let mut later = m.clone();
        later.issued_at_s = 11.0;
        assert_eq!(verify(&later, &trusted), Err(SealError::Forged));
        let mut renonced = m.clone();
        if let Some(s) = renonced.seal.as_mut() {
            s.nonce = hex::encode([2u8; NONCE_BYTES]);
        }
        assert_eq!(verify(&renonced, &trusted), Err(SealError::Forged));
        let mut engage = m.clone();
        engage.engaged = true;
        assert_eq!(verify(&engage, &trusted), Err(SealError::Forged));
        // Signed by a key nobody pinned, or claiming a pinned key.
        let mut foreign = release(10.0);
        other.seal(&mut foreign, [1; NONCE_BYTES]);
        assert!(matches!(
            verify(&foreign, &trusted),
            Err(SealError::UnknownKey(_))
        ));
        if let Some(s) = foreign.seal.as_mut() {
            s.key = k.public().id();
        }
        assert_eq!(verify(&foreign, &trusted), Err(SealError::Forged));
        // A seal tied to where the message travels holds only there.
        let mut bound = release(10.0);
        k.seal_bound(&mut bound, [3; NONCE_BYTES], "robot-agent/r1#7");
        assert!(verify_bound(&bound, &trusted, "robot-agent/r1#7").is_ok());
        assert_eq!(
            verify_bound(&bound, &trusted, "robot-agent/r1#8"),
            Err(SealError::Forged)
        );
        assert_eq!(verify(&bound, &trusted), Err(SealError::Forged));
        // One spelling only: the same signature in capitals is not a valid seal.
        if let Some(seal) = bound.seal.as_mut() {
            assert!(seal.validate().is_ok());
            seal.sig = seal.sig.to_uppercase();
            assert!(seal.validate().is_err());
        }
    }

    #[test]
    fn keys_round_trip_through_pem_and_ids() {
        let k = SealKey::from_secret([9; 32]);
        let back = SealKey::from_pem(&k.to_pem()).expect("pem");
        assert_eq!(back.public(), k.public());
        let p = PublicKey::from_pem(&k.public().to_pem()).expect("pub pem");
        assert_eq!(p, k.public());
        assert_eq!(PublicKey::from_id(&p.id()), Ok(p));
        assert!(PublicKey::from_id("zz").is_err());
        assert!(SealKey::from_pem(
            "-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n"
        )
        .is_err());
    }
}
