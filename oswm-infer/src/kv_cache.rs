//! The key/value cache of an encoded context, in one place: per layer and per head, the
//! context tokens' keys transposed (`[d, n]`) and their values (`[n, d]`), each packed
//! in the panels the products read ([`crate::matmul`]), f32 or (for f16 models) f16.
//! Encoding writes it once ([`crate::model::Layer::forward_full`] packs each head with
//! [`pack_head`]), every query reads it ([`KvSlices::head`]), snapshots store and check
//! it ([`cache_lens`]).

use crate::config::ModelConfig;
use crate::matmul::{pack_into, packed_len, Weights, PANEL};
use alloc::vec::Vec;

/// The keys and values of every layer, laid out layer after layer, head after head.
#[derive(Debug, Clone)]
pub(crate) enum KvCache {
    /// f32 keys, values.
    F32(Vec<f32>, Vec<f32>),
    /// f16 keys, values (bits).
    F16(Vec<u16>, Vec<u16>),
}

impl KvCache {
    /// The cache of the f32 `keys` and `values` of all layers; with `half`, kept as f16
    /// (exact: [`pack_head`] has rounded them to f16 already).
    pub(crate) fn from_f32(keys: Vec<f32>, values: Vec<f32>, half: bool) -> Self {
        if half {
            let bits = |v: &[f32]| {
                v.iter()
                    .map(|x| half::f16::from_f32(*x).to_bits())
                    .collect()
            };
            KvCache::F16(bits(&keys), bits(&values))
        } else {
            KvCache::F32(keys, values)
        }
    }

    /// The keys and values of layer `l` of `nlayers`.
    pub(crate) fn layer(&self, l: usize, nlayers: usize) -> KvSlices<'_> {
        match self {
            KvCache::F32(k, v) => {
                let (kl, vl) = (k.len() / nlayers, v.len() / nlayers);
                KvSlices::F32(&k[l * kl..(l + 1) * kl], &v[l * vl..(l + 1) * vl])
            }
            KvCache::F16(k, v) => {
                let (kl, vl) = (k.len() / nlayers, v.len() / nlayers);
                KvSlices::F16(&k[l * kl..(l + 1) * kl], &v[l * vl..(l + 1) * vl])
            }
        }
    }

    /// Bytes of the cache (what every query reads besides the weights).
    pub(crate) fn bytes(&self) -> usize {
        match self {
            KvCache::F32(k, v) => 4 * (k.len() + v.len()),
            KvCache::F16(k, v) => 2 * (k.len() + v.len()),
        }
    }
}

/// One layer's cached keys and values, per head packed as [`pack_head`] stores them.
#[derive(Debug, Clone, Copy)]
pub enum KvSlices<'a> {
    /// f32 keys, values.
    F32(&'a [f32], &'a [f32]),
    /// f16 keys, values.
    F16(&'a [u16], &'a [u16]),
}

impl<'a> KvSlices<'a> {
    /// The packed transposed keys (`[d, keys]`) and packed values (`[keys, d]`) of `head`.
    pub fn head(
        &self,
        config: &ModelConfig,
        head: usize,
        keys: usize,
    ) -> (Weights<'a>, Weights<'a>) {
        let (d, kl, vl) = (
            config.head_dim(),
            head_keys_len(config, keys),
            head_values_len(config, keys),
        );
        let (kr, vr) = (head * kl..(head + 1) * kl, head * vl..(head + 1) * vl);
        match *self {
            KvSlices::F32(k, v) => (
                Weights::F32 {
                    data: &k[kr],
                    k: d,
                    n: keys,
                },
                Weights::F32 {
                    data: &v[vr],
                    k: keys,
                    n: d,
                },
            ),
            KvSlices::F16(k, v) => (
                Weights::F16 {
                    data: &k[kr],
                    k: d,
                    n: keys,
                },
                Weights::F16 {
                    data: &v[vr],
                    k: keys,
                    n: d,
                },
            ),
        }
    }
}

/// Elements of one head's packed transposed keys for `keys` context tokens.
pub fn head_keys_len(config: &ModelConfig, keys: usize) -> usize {
    packed_len(config.head_dim(), keys)
}

/// Elements of one head's packed values for `keys` context tokens.
pub fn head_values_len(config: &ModelConfig, keys: usize) -> usize {
    packed_len(keys, config.head_dim())
}

/// Elements of the packed keys and values of all layers for `n` context tokens, or
/// `None` on overflow ([`head_keys_len`] and [`head_values_len`] per head, checked: a
/// snapshot's length comes from outside).
pub(crate) fn cache_lens(c: &ModelConfig, n: usize) -> Option<(usize, usize)> {
    let d = c.head_dim();
    let padded = |v: usize| v.div_ceil(PANEL).checked_mul(PANEL);
    let keys = d.checked_mul(padded(n)?)?;
    let values = n.checked_mul(padded(d)?)?;
    let per = |v: usize| v.checked_mul(c.nhead)?.checked_mul(c.nlayers);
    Some((per(keys)?, per(values)?))
}

/// Packs `head`'s keys and values of `keys` tokens from the projections `k` and `v`
/// (`[keys, e]`, row-major) into `kt` ([`head_keys_len`]) and `vp` ([`head_values_len`]);
/// with `half`, rounds them to f16 as the cache of an f16 model keeps them, so that the
/// full forward attends to exactly what later queries read.
pub(crate) fn pack_head(
    config: &ModelConfig,
    (head, keys): (usize, usize),
    (k, v): (&[f32], &[f32]),
    (kt, vp): (&mut [f32], &mut [f32]),
    half: bool,
) {
    let (e, d) = (config.emsize, config.head_dim());
    pack_into(kt, d, keys, |i, c| k[c * e + head * d + i]);
    pack_into(vp, keys, d, |i, c| v[i * e + head * d + c]);
    if half {
        for x in kt.iter_mut().chain(vp.iter_mut()) {
            *x = half::f16::from_f32(*x).to_f32();
        }
    }
}
