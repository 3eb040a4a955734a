//! Context snapshots: an encoded [`Context`] saved and loaded, so a device steps a world
//! model without paying the encoding (one forward over every context transition).
//!
//! Layout: the 8 magic bytes `OSWMCTX\0`, then one postcard-encoded `Snapshot` (serde,
//! both `default-features = false`) and, from version 3, the postcard-encoded closed-form
//! baseline, and from version 4 the CRC-32 (IEEE) of every byte before it, 4 bytes
//! little-endian; nothing may follow. The body holds the fingerprint of the model that
//! encoded it, the dimensions and action space, the normalisation statistics, the
//! normalised rows (the naive oracle re-reads them), the episode starts, and every
//! layer's keys and values in the model's cache dtype (f32, or f16 as bits).
//!
//! Loading validates what the weight loader would: the magic and version, the model
//! (a snapshot of another model is refused), every length against the model's
//! configuration with overflow-checked arithmetic, and every number finite (standard
//! deviations also non-negative). Nothing in a snapshot can make loading panic or
//! allocate more than the snapshot's own size suggests (postcard's sequences preallocate
//! cautiously).

use crate::baseline::{Baseline, SlotLayout};
use crate::context::{ActionSpace, Context};
use crate::error::Error;
use crate::kv_cache::{cache_lens, KvCache};
use crate::model::Model;
use crate::normalisation::FeatureStats;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// The first bytes of every snapshot.
pub const MAGIC: [u8; 8] = *b"OSWMCTX\0";
/// The snapshot version this engine writes: 3 since a context carries its closed-form
/// baseline ([`crate::Baseline`]), postcard-encoded after the version-2 body. A version-2
/// file (no baseline: it was encoded before there was one) loads as `none`, which is
/// what encoded it. A version-1 file holds the key/value cache in whole panels, which this
/// engine would misread, so it is refused. Version 4 adds the trailing checksum, checked
/// before anything else is read; a version-3 file (no checksum) still loads.
pub const SNAPSHOT_VERSION: u32 = 4;

/// What a snapshot file holds after [`MAGIC`]: this body (the whole of a version-2 file),
/// then, from version 3, the [`Baseline`].
#[derive(Debug, Serialize, Deserialize)]
struct Snapshot {
    version: u32,
    model_fingerprint: u64,
    len: u64,
    state_dims: u64,
    /// 0: continuous (`action_n` = dims); 1: discrete (`action_n` = number of actions).
    action_kind: u8,
    action_n: u64,
    x_mean: Vec<f32>,
    x_std: Vec<f32>,
    y_mean: Vec<f32>,
    y_std: Vec<f32>,
    /// `[len, features]` each.
    x_norm: Vec<f32>,
    y_norm: Vec<f32>,
    /// `[starts, state_dims]`.
    start_states: Vec<f32>,
    cache: Cache,
}

/// The key/value cache in the model's dtype: per layer and head, the keys transposed and
/// packed, then the values packed (the layout [`Context`] keeps).
#[derive(Debug, Serialize, Deserialize)]
enum Cache {
    F32 { keys: Vec<f32>, values: Vec<f32> },
    F16 { keys: Vec<u16>, values: Vec<u16> },
}

fn bad(m: &'static str) -> Error {
    Error::Snapshot(m)
}

fn finite(v: &[f32], m: &'static str) -> Result<(), Error> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(bad(m))
    }
}

fn f16_finite(v: &[u16]) -> bool {
    // An f16 is NaN or infinite when its exponent bits are all ones.
    v.iter().all(|b| b & 0x7c00 != 0x7c00)
}

impl Context {
    /// The snapshot's bytes: [`MAGIC`] then the postcard-encoded context.
    pub fn to_snapshot(&self) -> Vec<u8> {
        let (action_kind, action_n) = match self.action_space {
            ActionSpace::Continuous { dims } => (0, dims as u64),
            ActionSpace::Discrete { n } => (1, n as u64),
        };
        let cache = match &self.cache {
            KvCache::F32(k, v) => Cache::F32 {
                keys: k.clone(),
                values: v.clone(),
            },
            KvCache::F16(k, v) => Cache::F16 {
                keys: k.clone(),
                values: v.clone(),
            },
        };
        let s = Snapshot {
            version: SNAPSHOT_VERSION,
            model_fingerprint: self.model_fingerprint,
            len: self.len as u64,
            state_dims: self.state_dims as u64,
            action_kind,
            action_n,
            x_mean: self.x_stats.mean.clone(),
            x_std: self.x_stats.std.clone(),
            y_mean: self.y_stats.mean.clone(),
            y_std: self.y_stats.std.clone(),
            x_norm: self.x_norm.clone(),
            y_norm: self.y_norm.clone(),
            start_states: self.start_states.clone(),
            cache,
        };
        let mut out = Vec::from(MAGIC);
        let body = postcard::to_allocvec(&s).expect("postcard writes any Snapshot to a Vec");
        out.extend_from_slice(&body);
        let baseline =
            postcard::to_allocvec(&self.baseline).expect("postcard writes any Baseline to a Vec");
        out.extend_from_slice(&baseline);
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// A context from a snapshot's bytes, for `model`, which must be the model that
    /// encoded it. Every field is validated before it is used.
    pub fn from_snapshot(model: &Model, bytes: &[u8]) -> Result<Context, Error> {
        let body = bytes
            .strip_prefix(&MAGIC[..])
            .ok_or(bad("not a context snapshot (no OSWMCTX magic)"))?;
        let (s, rest): (Snapshot, &[u8]) =
            postcard::take_from_bytes(body).map_err(|_| bad("malformed or truncated snapshot"))?;
        if s.version == 1 {
            return Err(bad(
                "a version-1 snapshot (an older key/value layout): encode the context again",
            ));
        }
        let baseline_of = |rest: &[u8]| {
            let (b, tail): (Baseline, &[u8]) = postcard::take_from_bytes(rest)
                .map_err(|_| bad("malformed or truncated baseline"))?;
            if tail.is_empty() {
                Ok(b)
            } else {
                Err(bad("trailing bytes after the snapshot"))
            }
        };
        let baseline = match s.version {
            2 => {
                if !rest.is_empty() {
                    return Err(bad("trailing bytes after the snapshot"));
                }
                Baseline::none()
            }
            3 => baseline_of(rest)?,
            SNAPSHOT_VERSION => {
                // The checksum first: a damaged file says so, whatever else it holds.
                let (covered, crc) = bytes
                    .split_last_chunk::<4>()
                    .ok_or(bad("malformed or truncated snapshot"))?;
                let (expected, found) = (u32::from_le_bytes(*crc), crc32fast::hash(covered));
                if found != expected {
                    return Err(Error::Checksum { expected, found });
                }
                baseline_of(&rest[..rest.len().saturating_sub(4)])?
            }
            _ => return Err(bad("unsupported snapshot version")),
        };
        if s.model_fingerprint != model.fingerprint {
            return Err(Error::ContextModelMismatch);
        }
        let c = model.config;
        let to_usize = |v: u64| usize::try_from(v).map_err(|_| bad("a size exceeds this machine"));
        let (n, ds, an) = (
            to_usize(s.len)?,
            to_usize(s.state_dims)?,
            to_usize(s.action_n)?,
        );
        if n < 2 {
            return Err(Error::ContextTooSmall(n));
        }
        if ds == 0 || ds > c.max_state_dims {
            return Err(Error::DimsOutOfRange {
                what: "state",
                dims: ds,
                max: c.max_state_dims,
            });
        }
        let action_space = match (s.action_kind, an) {
            (0, dims) if (1..=c.max_action_dims).contains(&dims) => {
                ActionSpace::Continuous { dims }
            }
            (1, n) if n >= 1 => ActionSpace::Discrete { n },
            _ => return Err(bad("action space out of range for the model")),
        };
        let f = c.features();
        for (v, m) in [
            (&s.x_mean, "x mean has the wrong length"),
            (&s.x_std, "x std has the wrong length"),
            (&s.y_mean, "y mean has the wrong length"),
            (&s.y_std, "y std has the wrong length"),
        ] {
            if v.len() != f {
                return Err(bad(m));
            }
        }
        finite(&s.x_mean, "x mean is not finite")?;
        finite(&s.y_mean, "y mean is not finite")?;
        for std in [&s.x_std, &s.y_std] {
            if !std.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(bad("a std is negative or not finite"));
            }
        }
        let rows = n.checked_mul(f).ok_or(bad("a size exceeds this machine"))?;
        if s.x_norm.len() != rows || s.y_norm.len() != rows {
            return Err(bad("normalised rows have the wrong length"));
        }
        finite(&s.x_norm, "normalised x is not finite")?;
        finite(&s.y_norm, "normalised y is not finite")?;
        if !s.start_states.len().is_multiple_of(ds) {
            return Err(bad("episode starts are not whole states"));
        }
        finite(&s.start_states, "an episode start is not finite")?;
        let (kl, vl) = cache_lens(&c, n).ok_or(bad("a size exceeds this machine"))?;
        let cache = match s.cache {
            Cache::F32 { keys, values } if !model.half_cache => {
                if keys.len() != kl || values.len() != vl {
                    return Err(bad("keys or values have the wrong length"));
                }
                finite(&keys, "a key or value is not finite")?;
                finite(&values, "a key or value is not finite")?;
                KvCache::F32(keys, values)
            }
            Cache::F16 { keys, values } if model.half_cache => {
                if keys.len() != kl || values.len() != vl {
                    return Err(bad("keys or values have the wrong length"));
                }
                if !(f16_finite(&keys) && f16_finite(&values)) {
                    return Err(bad("a key or value is not finite"));
                }
                KvCache::F16(keys, values)
            }
            _ => return Err(bad("cache dtype differs from the model's")),
        };
        baseline
            .validate(&SlotLayout::new(&c, ds, action_space))
            .map_err(bad)?;
        Ok(Context {
            config: c,
            model_fingerprint: model.fingerprint,
            state_dims: ds,
            action_space,
            x_stats: FeatureStats {
                mean: s.x_mean,
                std: s.x_std,
            },
            y_stats: FeatureStats {
                mean: s.y_mean,
                std: s.y_std,
            },
            x_norm: s.x_norm,
            y_norm: s.y_norm,
            cache,
            len: n,
            start_states: s.start_states,
            baseline,
        })
    }
}
