//! A minimal TensorBoard event-file writer for scalar summaries (no maintained crate writes them:
//! `tensorboard-rs` was last released with the `auto-diff` project and pulls in an old protobuf).
//!
//! Format: a TFRecord stream — per record `u64 length`, `u32 masked CRC32C(length)`, the bytes,
//! `u32 masked CRC32C(bytes)`, little endian, with `mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`
//! — of `tensorflow.Event` protobuf messages: `wall_time` (field 1, double), `step` (field 2,
//! int64), `file_version` (field 3, string, first record `"brain.Event:2"`) and `summary`
//! (field 5) holding `Summary.Value { tag (1, string), simple_value (2, float) }` entries.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as TFRecord uses.
pub fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0x82F6_3B78
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(field: u32, wire: u32, out: &mut Vec<u8>) {
    varint(((field << 3) | wire) as u64, out);
}

fn bytes_field(field: u32, data: &[u8], out: &mut Vec<u8>) {
    key(field, 2, out);
    varint(data.len() as u64, out);
    out.extend_from_slice(data);
}

/// Encodes one `Event` with `wall_time`, `step` and either a file version or scalar values.
fn event(
    wall_time: f64,
    step: i64,
    file_version: Option<&str>,
    scalars: &[(&str, f32)],
) -> Vec<u8> {
    let mut e = Vec::new();
    key(1, 1, &mut e);
    e.extend_from_slice(&wall_time.to_le_bytes());
    key(2, 0, &mut e);
    varint(step as u64, &mut e);
    if let Some(v) = file_version {
        bytes_field(3, v.as_bytes(), &mut e);
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            let mut v = Vec::new();
            bytes_field(1, tag.as_bytes(), &mut v);
            key(2, 5, &mut v);
            v.extend_from_slice(&value.to_le_bytes());
            bytes_field(1, &v, &mut summary);
        }
        bytes_field(5, &summary, &mut e);
    }
    e
}

/// Appends scalar summaries to `<dir>/events.out.tfevents.<time>.pfg`.
pub struct EventWriter {
    file: std::fs::File,
    path: PathBuf,
}

impl EventWriter {
    /// Creates the event file in `dir` and writes the version record.
    pub fn create(dir: &Path) -> Result<Self> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let path = dir.join(format!("events.out.tfevents.{}.pfg", now as u64));
        let file = std::fs::File::create(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        let mut w = EventWriter { file, path };
        w.record(&event(now, 0, Some("brain.Event:2"), &[]))?;
        Ok(w)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut buf = Vec::with_capacity(data.len() + 16);
        buf.extend_from_slice(&len);
        buf.extend_from_slice(&masked_crc(&len).to_le_bytes());
        buf.extend_from_slice(data);
        buf.extend_from_slice(&masked_crc(data).to_le_bytes());
        self.file.write_all(&buf).map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Writes `(tag, value)` scalars at `step` (non-finite values are skipped).
    pub fn scalars(&mut self, step: i64, values: &[(&str, f64)]) -> Result<()> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let v: Vec<(&str, f32)> = values
            .iter()
            .filter(|(_, x)| x.is_finite())
            .map(|(t, x)| (*t, *x as f32))
            .collect();
        self.record(&event(now, step, None, &v))?;
        self.file.flush().map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// Reads back the scalar `(step, tag, value)` entries of an event file written by
/// [`EventWriter`], checking every CRC (for tests and for reading runs without TensorBoard).
pub fn read_scalars(path: &Path) -> Result<Vec<(i64, String, f32)>> {
    let data = std::fs::read(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let bad = |m: &str| Error::InvalidArgument {
        what: format!("event file {}", path.display()),
        message: m.into(),
    };
    let mut out = Vec::new();
    let mut i = 0;
    let varint_at = |d: &[u8], j: &mut usize| -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *d.get(*j)?;
            *j += 1;
            v |= ((b & 0x7f) as u64) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    };
    while i < data.len() {
        let len_bytes = data.get(i..i + 8).ok_or_else(|| bad("truncated length"))?;
        let len = u64::from_le_bytes(len_bytes.try_into().map_err(|_| bad("length"))?) as usize;
        let crc = u32::from_le_bytes(
            data.get(i + 8..i + 12)
                .ok_or_else(|| bad("truncated crc"))?
                .try_into()
                .map_err(|_| bad("crc"))?,
        );
        if crc != masked_crc(len_bytes) {
            return Err(bad("length CRC mismatch"));
        }
        let body = data
            .get(i + 12..i + 12 + len)
            .ok_or_else(|| bad("truncated record"))?;
        let crc = u32::from_le_bytes(
            data.get(i + 12 + len..i + 16 + len)
                .ok_or_else(|| bad("truncated crc"))?
                .try_into()
                .map_err(|_| bad("crc"))?,
        );
        if crc != masked_crc(body) {
            return Err(bad("data CRC mismatch"));
        }
        i += 16 + len;
        // Parse Event: step (2) and summary (5) → values (1) → tag (1), simple_value (2).
        let (mut j, mut step) = (0usize, 0i64);
        while j < body.len() {
            let k = varint_at(body, &mut j).ok_or_else(|| bad("key"))?;
            match (k >> 3, k & 7) {
                (1, 1) => j += 8,
                (2, 0) => step = varint_at(body, &mut j).ok_or_else(|| bad("step"))? as i64,
                (_, 2) => {
                    let l = varint_at(body, &mut j).ok_or_else(|| bad("len"))? as usize;
                    let sub = body.get(j..j + l).ok_or_else(|| bad("field"))?;
                    if k >> 3 == 5 {
                        let mut s = 0;
                        while s < sub.len() {
                            let _ = varint_at(sub, &mut s);
                            let vl = varint_at(sub, &mut s).ok_or_else(|| bad("value"))? as usize;
                            let val = sub.get(s..s + vl).ok_or_else(|| bad("value"))?;
                            s += vl;
                            let (mut t, mut tag, mut x) = (0, String::new(), f32::NAN);
                            while t < val.len() {
                                let kk = varint_at(val, &mut t).ok_or_else(|| bad("value key"))?;
                                if kk == (1 << 3) | 2 {
                                    let tl =
                                        varint_at(val, &mut t).ok_or_else(|| bad("tag"))? as usize;
                                    tag = String::from_utf8_lossy(
                                        val.get(t..t + tl).ok_or_else(|| bad("tag"))?,
                                    )
                                    .into();
                                    t += tl;
                                } else if kk == (2 << 3) | 5 {
                                    x = f32::from_le_bytes(
                                        val.get(t..t + 4)
                                            .ok_or_else(|| bad("float"))?
                                            .try_into()
                                            .map_err(|_| bad("float"))?,
                                    );
                                    t += 4;
                                } else {
                                    return Err(bad("unexpected value field"));
                                }
                            }
                            out.push((step, tag, x));
                        }
                    }
                    j += l;
                }
                _ => return Err(bad("unexpected event field")),
            }
        }
    }
    Ok(out)
}
