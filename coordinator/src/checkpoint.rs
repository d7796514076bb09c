//! Checkpoints of a run: 8 magic bytes (`HMASCKPT` for a GA run, `HMASPRTO` for a Pareto run),
//! a format version, the payload length, its SHA-256, then the bincode payload (the config
//! text, its model hash and the whole search state).
//! Written atomically (temp file, fsync, rename, fsync of the directory), so a crash at any
//! moment leaves either the previous or the new checkpoint, never a torn one.

use crate::evaluated::RunState;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"HMASCKPT";
/// 3: genomes carry the tuned filter knobs after the weights (`[sensing] tune`).
/// 4: the search settings record the tied weights (`[ga] tie_left_right`); a tied genome holds
/// one gene per free weight.
pub const FORMAT_VERSION: u32 = 4;
const HEADER: usize = 8 + 4 + 8 + 32;

/// A search state a checkpoint can hold: its magic bytes, what a person calls it, and the
/// field checks a state read from outside must pass.
pub trait Stored: Serialize + DeserializeOwned + Clone {
    const MAGIC: &'static [u8; 8];
    /// "GA run", "Pareto run".
    const KIND: &'static str;
    fn check(&self) -> Result<(), String>;
}

impl Stored for RunState {
    const MAGIC: &'static [u8; 8] = MAGIC;
    const KIND: &'static str = "GA run";
    fn check(&self) -> Result<(), String> {
        hmas_ga::GaState::check(self)
    }
}

/// Every kind of checkpoint, by magic bytes (for `hmas resume`, which continues either).
pub const KINDS: [(&[u8; 8], &str); 2] = [(MAGIC, "GA run"), (b"HMASPRTO", "Pareto run")];

/// The kind of run whose checkpoint `bytes` starts, if any.
pub fn kind_of(bytes: &[u8]) -> Option<&'static str> {
    KINDS
        .iter()
        .find(|(m, _)| bytes.len() >= 8 && &bytes[..8] == *m)
        .map(|(_, k)| *k)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "S: Serialize + DeserializeOwned")]
pub struct Checkpoint<S = RunState> {
    /// The run's configuration, as TOML.
    pub config_toml: String,
    /// `Config::model_hash` of that configuration.
    pub model_hash: [u8; 32],
    pub state: S,
    /// What computed the cached outcomes ([`build_identity`]); empty until a session records it.
    pub build: String,
}

/// The identity of this build's evaluation of a configuration: the version and the evaluation
/// identity (`hmas_model::evaluator::evaluation_identity`, which fingerprints the exact bits of
/// one evaluation), so that a build whose numerics differ, or a machine whose arithmetic does,
/// is told apart however it was built. A resume under another identity would mix cached
/// outcomes of two evaluators.
pub fn build_identity(evaluation_identity: &[u8; 32]) -> String {
    format!(
        "hmas {} evaluator {}",
        env!("CARGO_PKG_VERSION"),
        hmas_proto::hex(&evaluation_identity[..8])
    )
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{0} is not an hmas checkpoint (wrong magic bytes): give the run directory or its checkpoint.bin")]
    Foreign(String),
    #[error("{path} holds a {found}, not a {expected}")]
    OtherKind {
        path: String,
        found: &'static str,
        expected: &'static str,
    },
    #[error("{path} has checkpoint format {found}; this hmas reads format {FORMAT_VERSION}: resume it with the hmas version that wrote it")]
    Version { path: String, found: u32 },
    #[error("{path} is truncated ({len} bytes, expected {expected}): the run directory's previous checkpoint is gone; restart the run")]
    Truncated {
        path: String,
        len: usize,
        expected: usize,
    },
    #[error("{0} is corrupt (checksum mismatch): it was not modified; restart the run or restore the file")]
    Corrupt(String),
    #[error("{path} cannot be decoded: {msg}")]
    Decode { path: String, msg: String },
}

fn io(path: &Path, source: std::io::Error) -> CheckpointError {
    CheckpointError::Io {
        path: path.display().to_string(),
        source,
    }
}

pub fn encode<S: Stored>(c: &Checkpoint<S>) -> Vec<u8> {
    let payload =
        bincode::serde::encode_to_vec(c, bincode::config::standard()).expect("encodable state");
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(S::MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&payload));
    out.extend_from_slice(&payload);
    out
}

/// A GA run's checkpoint.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
    decode_as(bytes, path)
}

/// A checkpoint of the search state `S`: header, checksum, payload and the state's own checks.
pub fn decode_as<S: Stored>(bytes: &[u8], path: &Path) -> Result<Checkpoint<S>, CheckpointError> {
    let p = path.display().to_string();
    if bytes.len() < 8 || &bytes[..8] != S::MAGIC {
        return Err(match kind_of(bytes) {
            Some(found) => CheckpointError::OtherKind {
                path: p,
                found,
                expected: S::KIND,
            },
            None => CheckpointError::Foreign(p),
        });
    }
    if bytes.len() < HEADER {
        return Err(CheckpointError::Truncated {
            path: p,
            len: bytes.len(),
            expected: HEADER,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: p,
            found: version,
        });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes")) as usize;
    let expected = HEADER.saturating_add(len);
    if bytes.len() != expected {
        return Err(CheckpointError::Truncated {
            path: p,
            len: bytes.len(),
            expected,
        });
    }
    let payload = &bytes[HEADER..];
    if Sha256::digest(payload).as_slice() != &bytes[20..52] {
        return Err(CheckpointError::Corrupt(p));
    }
    let undecodable = |msg: String| CheckpointError::Decode {
        path: p.clone(),
        msg,
    };
    let c: Checkpoint<S> = bincode::serde::decode_from_slice(payload, bincode::config::standard())
        .map_err(|e| undecodable(e.to_string()))?
        .0;
    c.state.check().map_err(|msg| CheckpointError::Decode {
        path: p.clone(),
        msg: format!("{msg}: it was not written by hmas as it is; restart the run"),
    })?;
    Ok(c)
}

pub fn read<S: Stored>(path: &Path) -> Result<Checkpoint<S>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
    decode_as(&bytes, path)
}

/// The kind of run a checkpoint file holds ("GA run", "Pareto run").
pub fn kind(path: &Path) -> Result<&'static str, CheckpointError> {
    let mut head = [0u8; 8];
    let mut f = std::fs::File::open(path).map_err(|e| io(path, e))?;
    use std::io::Read;
    let n = f.read(&mut head).map_err(|e| io(path, e))?;
    kind_of(&head[..n]).ok_or_else(|| CheckpointError::Foreign(path.display().to_string()))
}

/// Writes `bytes` to `path` atomically: a crash leaves the old file or the new one. The temp
/// file's name is unique to this process and call, so two writers never share one; it is
/// removed when the write fails (e.g. a full disk). The directory is fsynced so the rename
/// itself is durable; a file system that cannot sync directories (EINVAL) is accepted.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = path
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match std::fs::File::open(dir).and_then(|d| d.sync_all()) {
        Err(e) if e.kind() != std::io::ErrorKind::InvalidInput => Err(e),
        _ => Ok(()),
    }
}

pub fn write<S: Stored>(path: &Path, c: &Checkpoint<S>) -> std::io::Result<()> {
    write_atomic(path, &encode(c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RunConfig;

    fn sample() -> Checkpoint {
        let run = RunConfig::default();
        Checkpoint {
            config_toml: run.to_toml_string(),
            model_hash: run.model.model_hash(),
            state: RunState::new(run.ga_settings(), &[]),
            build: "test".into(),
        }
    }

    #[test]
    fn round_trip_and_every_kind_of_damage() {
        let p = Path::new("checkpoint.bin");
        let bytes = encode(&sample());
        let back = decode(&bytes, p).unwrap();
        assert_eq!(back.state.population, sample().state.population);
        assert!(matches!(
            decode(b"PK\x03\x04 a zip file", p),
            Err(CheckpointError::Foreign(_))
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 10], p),
            Err(CheckpointError::Truncated { .. })
        ));
        let mut flipped = bytes.clone();
        let mid = HEADER + (bytes.len() - HEADER) / 2;
        flipped[mid] ^= 0x40;
        assert!(matches!(
            decode(&flipped, p),
            Err(CheckpointError::Corrupt(_))
        ));
        // A consistent checksum over an inconsistent state (an individual with 14 genes) is
        // refused by the field checks, not left to panic later.
        let mut odd = sample();
        odd.state.population[3].pop();
        match decode(&encode(&odd), p) {
            Err(CheckpointError::Decode { msg, .. }) => {
                assert!(msg.contains("an individual with 14 genes"), "{msg}")
            }
            other => panic!("{other:?}"),
        }
        for old in [1, 2, 3, 9] {
            let mut v = bytes.clone();
            v[8] = old;
            match decode(&v, p) {
                Err(e @ CheckpointError::Version { .. }) => {
                    assert!(e.to_string().contains(&format!("format {old}")), "{e}")
                }
                other => panic!("{other:?}"),
            }
        }
    }
}
