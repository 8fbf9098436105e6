//! The protobuf wire format as far as ONNX needs it: a message encoder ([`Pb`]) and a reader of
//! a model's `metadata_props`.

/// A protobuf message being encoded.
#[derive(Default)]
pub(super) struct Pb(pub(super) Vec<u8>);

impl Pb {
    pub(super) fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    pub(super) fn key(&mut self, field: u32, wire: u8) {
        self.varint(((field as u64) << 3) | wire as u64);
    }

    /// An `int64`/`int32`/enum field (wire type 0; negatives as ten-byte two's complement).
    pub(super) fn int(&mut self, field: u32, v: i64) {
        self.key(field, 0);
        self.varint(v as u64);
    }

    /// A `float` field (wire type 5).
    pub(super) fn float(&mut self, field: u32, v: f32) {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    /// A length-delimited field (wire type 2): bytes, a string or an encoded message.
    pub(super) fn bytes(&mut self, field: u32, b: &[u8]) {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
    }

    pub(super) fn str(&mut self, field: u32, s: &str) {
        self.bytes(field, s.as_bytes());
    }

    pub(super) fn msg(&mut self, field: u32, m: Pb) {
        self.bytes(field, &m.0);
    }
}

/// The `metadata_props` of an ONNX model (`ModelProto` field 14, each a `StringStringEntryProto`
/// of key (1) and value (2)), in file order. A malformed protobuf is an error saying what is
/// wrong (a truncated field or varint, an unknown wire type, a string that is not UTF-8).
pub fn onnx_metadata(bytes: &[u8]) -> std::result::Result<Vec<(String, String)>, String> {
    let mut out = Vec::new();
    for (field, value) in pb_fields(bytes)? {
        if let (14, PbValue::Bytes(entry)) = (field, value) {
            let (mut key, mut val) = (String::new(), String::new());
            for (f, v) in pb_fields(entry)? {
                let text = |v: PbValue| match v {
                    PbValue::Bytes(b) => String::from_utf8(b.to_vec())
                        .map_err(|_| "a metadata string is not UTF-8".to_string()),
                    PbValue::Other => Err("a metadata entry field is not a string".to_string()),
                };
                match f {
                    1 => key = text(v)?,
                    2 => val = text(v)?,
                    _ => {}
                }
            }
            out.push((key, val));
        }
    }
    Ok(out)
}

/// A protobuf field's value: length-delimited bytes, or another wire type (skipped).
pub(super) enum PbValue<'a> {
    Bytes(&'a [u8]),
    Other,
}

/// The top-level fields of a protobuf message.
pub(super) fn pb_fields(mut b: &[u8]) -> std::result::Result<Vec<(u64, PbValue<'_>)>, String> {
    pub(super) fn varint(b: &mut &[u8], total: usize) -> std::result::Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = b.split_first().ok_or_else(|| {
                format!("protobuf ends inside a varint at byte {}", total - b.len())
            })?;
            *b = rest;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("protobuf varint longer than 10 bytes".into())
    }
    let total = b.len();
    let mut out = Vec::new();
    while !b.is_empty() {
        let key = varint(&mut b, total)?;
        let (field, wire) = (key >> 3, key & 7);
        let skip = |b: &mut &[u8], n: usize| -> std::result::Result<(), String> {
            if b.len() < n {
                return Err(format!("protobuf field {field} runs past the end"));
            }
            *b = &b[n..];
            Ok(())
        };
        match wire {
            0 => {
                varint(&mut b, total)?;
                out.push((field, PbValue::Other));
            }
            1 => {
                skip(&mut b, 8)?;
                out.push((field, PbValue::Other));
            }
            2 => {
                let n = varint(&mut b, total)? as usize;
                if b.len() < n {
                    return Err(format!("protobuf field {field} runs past the end"));
                }
                let (v, rest) = b.split_at(n);
                b = rest;
                out.push((field, PbValue::Bytes(v)));
            }
            5 => {
                skip(&mut b, 4)?;
                out.push((field, PbValue::Other));
            }
            w => {
                return Err(format!(
                    "protobuf wire type {w} at byte {}",
                    total - b.len()
                ));
            }
        }
    }
    Ok(out)
}
