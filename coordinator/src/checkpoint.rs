//! Checkpoints of a GA run: `HMASCKPT` magic, a format version, the payload length, its
//! SHA-256, then the bincode payload (the config text, its model hash and the whole GA state).
//! Written atomically (temp file, fsync, rename, fsync of the directory), so a crash at any
//! moment leaves either the previous or the new checkpoint, never a torn one.

use crate::evaluated::RunState;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"HMASCKPT";
pub const FORMAT_VERSION: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 32;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The run's configuration, as TOML.
    pub config_toml: String,
    /// `Config::model_hash` of that configuration.
    pub model_hash: [u8; 32],
    pub state: RunState,
    /// What computed the cached outcomes ([`build_identity`]); empty for format 1 files.
    pub build: String,
}

/// Format 1: the same without `build`.
#[derive(Deserialize)]
struct CheckpointV1 {
    config_toml: String,
    model_hash: [u8; 32],
    state: RunState,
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

pub fn encode(c: &Checkpoint) -> Vec<u8> {
    let payload =
        bincode::serde::encode_to_vec(c, bincode::config::standard()).expect("encodable state");
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&payload));
    out.extend_from_slice(&payload);
    out
}

pub fn decode(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
    let p = path.display().to_string();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(CheckpointError::Foreign(p));
    }
    if bytes.len() < HEADER {
        return Err(CheckpointError::Truncated {
            path: p,
            len: bytes.len(),
            expected: HEADER,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION && version != 1 {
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
    let undecodable = |e: bincode::error::DecodeError| CheckpointError::Decode {
        path: p.clone(),
        msg: e.to_string(),
    };
    let c = if version == 1 {
        let (c, _): (CheckpointV1, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(undecodable)?;
        Checkpoint {
            config_toml: c.config_toml,
            model_hash: c.model_hash,
            state: c.state,
            build: String::new(),
        }
    } else {
        bincode::serde::decode_from_slice(payload, bincode::config::standard())
            .map_err(undecodable)?
            .0
    };
    c.state.check().map_err(|msg| CheckpointError::Decode {
        path: p.clone(),
        msg: format!("{msg}: it was not written by hmas as it is; restart the run"),
    })?;
    Ok(c)
}

pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
    decode(&bytes, path)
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

pub fn write(path: &Path, c: &Checkpoint) -> std::io::Result<()> {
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
        let mut v2 = bytes.clone();
        v2[8] = 9;
        assert!(matches!(
            decode(&v2, p),
            Err(CheckpointError::Version { found: 9, .. })
        ));
    }
}
