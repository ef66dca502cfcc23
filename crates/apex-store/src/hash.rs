//! Canonical JSON, content hashes and token secrets.

use rand::RngCore;
use serde_json::Value;
use sha2::{Digest, Sha256};

/// The canonical text of a JSON value: object keys sorted (by their UTF-8
/// bytes), no whitespace, numbers as `serde_json` prints them (integers in
/// decimal, floats in the shortest form that reads back to the same bits, so
/// `-0.0` and `0.0` differ, as their bits do).
///
/// Independent of whether `serde_json` keeps insertion order in maps.
pub fn canonical_json(value: &Value) -> String {
    let mut out = String::new();
    write_canonical(value, &mut out);
    out
}

fn write_canonical(value: &Value, out: &mut String) {
    match value {
        Value::Null => out.push_str("null"),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => out.push_str(&n.to_string()),
        Value::String(s) => write_string(s, out),
        Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(item, out);
            }
            out.push(']');
        }
        Value::Object(map) => {
            let mut entries: Vec<(&String, &Value)> = map.iter().collect();
            entries.sort_unstable_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
            out.push('{');
            for (i, (key, item)) in entries.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_string(key, out);
                out.push(':');
                write_canonical(item, out);
            }
            out.push('}');
        }
    }
}

fn write_string(s: &str, out: &mut String) {
    // serde_json's escaping of a plain string cannot fail.
    match serde_json::to_string(s) {
        Ok(quoted) => out.push_str(&quoted),
        Err(_) => out.push_str("\"\""),
    }
}

/// sha256 hex of the canonical JSON of `value`: the key of problem specs and
/// decision vectors in the evaluation cache.
pub fn json_hash(value: &Value) -> String {
    sha256_hex(canonical_json(value).as_bytes())
}

/// The hash of a job's problem: its spec's [`json_hash`] for evaluation
/// version 1 (the hash from before versions were part of it, so the caches
/// written then stay valid: their results are version 1's), and for a later
/// version the hash of the spec and the version together.
pub fn problem_hash(problem_spec: &Value, evaluation_version: u32) -> String {
    if evaluation_version == 1 {
        json_hash(problem_spec)
    } else {
        json_hash(&serde_json::json!({
            "evaluation_version": evaluation_version,
            "problem": problem_spec,
        }))
    }
}

/// The evaluation cache's key for decision vector `x_hash` of problem
/// `problem_hash` (both [`json_hash`]es): the first 128 bits of
/// SHA-256 of `problem_hash ":" x_hash`. 128 bits keep the cache's index small
/// (its inserts land at random pages) while a collision stays out of reach.
pub fn cache_key(problem_hash: &str, x_hash: &str) -> [u8; 16] {
    let mut h = Sha256::new();
    h.update(problem_hash.as_bytes());
    h.update(b":");
    h.update(x_hash.as_bytes());
    let digest = h.finalize();
    let mut key = [0u8; 16];
    key.copy_from_slice(&digest[..16]);
    key
}

/// Lower-case hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[usize::from(b >> 4)] as char);
        s.push(DIGITS[usize::from(b & 0x0f)] as char);
    }
    s
}

/// Prefix of every token secret, so that leaked secrets are easy to grep for.
pub const SECRET_PREFIX: &str = "apex_";

/// A new bearer secret: the prefix and 256 random bits from the OS, in hex.
pub(crate) fn new_secret() -> String {
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    format!("{SECRET_PREFIX}{}", hex(&bytes))
}

/// What is stored for a secret.
pub(crate) fn secret_hash(secret: &str) -> String {
    sha256_hex(secret.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn canonical_json_sorts_keys_and_keeps_float_bits() {
        let a = json!({"b": [1, 2.5, -0.0], "a": {"z": null, "y": "é\"q"}});
        let b: Value =
            serde_json::from_str(r#"{ "a": {"y": "é\"q", "z": null}, "b": [1, 2.5, -0.0] }"#)
                .unwrap();
        assert_eq!(
            canonical_json(&a),
            r#"{"a":{"y":"é\"q","z":null},"b":[1,2.5,-0.0]}"#
        );
        assert_eq!(json_hash(&a), json_hash(&b));
        assert_ne!(json_hash(&json!([0.0])), json_hash(&json!([-0.0])));
        assert_ne!(
            json_hash(&json!([0.1])),
            json_hash(&json!([0.1 + f64::EPSILON]))
        );
        assert_eq!(json_hash(&json!(1)).len(), 64);
    }

    #[test]
    fn secrets_are_random_and_hashed() {
        let a = new_secret();
        let b = new_secret();
        assert_ne!(a, b);
        assert!(a.starts_with(SECRET_PREFIX));
        assert_eq!(a.len(), SECRET_PREFIX.len() + 64);
        assert_ne!(secret_hash(&a), a);
        assert_eq!(secret_hash(&a), secret_hash(&a.clone()));
    }
}
